"""Episode log / resume / meta (eval.records) and executors (graspenvs.executor)."""

import json
import os
import time

import pytest

from eval.records import EpisodeLog, read_summary, write_summary
from graspenvs.executor import (
    Executor,
    InProcessExecutor,
    Job,
    JobError,
    LocalProcessExecutor,
)


def rec(key, success=True, **kw):
    r = {
        "key": key,
        "task": "pick",
        "split": "seen",
        "case_id": key.split("/")[0],
        "run": 0,
        "seed": 1234,
        "policy": "p",
        "proposer": "q",
        "success": success,
        "attempts": 1,
        "grasp_successes": 1,
        "objects_initial": 15,
        "objects_removed": 1,
        "termination": "success",
        "wall_time_s": 0.5,
        "instruction": "give me the mug",
        "attempt_log": [{"grasp": [0.1, 0.2, 0.3], "lifted": True}],
    }
    r.update(kw)
    return r


def lines(path):
    return path.read_text().splitlines()


# ----------------------------------------------------------------------------- EpisodeLog
def test_append_and_load_roundtrip(tmp_path):
    log = EpisodeLog(tmp_path / "out")
    assert log.load() == [] and log.done_keys() == set()
    a, b = rec("c0/run00"), rec("c0/run01", success=False)
    log.append(a)
    log.append(b)
    again = EpisodeLog(tmp_path / "out")
    assert again.load() == [a, b]
    assert again.done_keys() == {"c0/run00", "c0/run01"}
    assert len(lines(tmp_path / "out" / "episodes.jsonl")) == 2
    with pytest.raises(ValueError, match="already"):
        again.append(a)
    with pytest.raises(TypeError, match="key"):
        again.append({"success": True})


def test_jsonl_path_form(tmp_path):
    log = EpisodeLog(tmp_path / "episodes.jsonl")
    log.append(rec("x/run00"))
    assert log.meta_path == tmp_path / "meta.json"
    assert EpisodeLog(tmp_path).done_keys() == {"x/run00"}


def test_truncated_last_line_resume_repairs_file(tmp_path):
    log = EpisodeLog(tmp_path)
    good = [rec(f"c0/run{i:02d}") for i in range(3)]
    for r in good:
        log.append(r)
    path = tmp_path / "episodes.jsonl"
    # a killed run: half of a 4th line, no newline
    partial = json.dumps(rec("c0/run03"))[:40]
    with open(path, "a") as f:
        f.write(partial)

    resumed = EpisodeLog(tmp_path)
    with pytest.warns(RuntimeWarning, match="line 4"):
        loaded = resumed.load()
    assert loaded == good
    assert resumed.done_keys() == {r["key"] for r in good}

    new = rec("c0/run03")
    resumed.append(new)
    text = path.read_text()
    assert partial not in lines(path)
    assert text.endswith("\n")
    assert [json.loads(x) for x in lines(path)] == good + [new]
    # a clean file now: no warning at all
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert EpisodeLog(tmp_path).load() == good + [new]


def test_append_without_load_still_repairs(tmp_path):
    path = tmp_path / "episodes.jsonl"
    path.write_text(json.dumps(rec("a/run00")) + "\n" + '{"key": "a/ru')
    log = EpisodeLog(tmp_path)
    log.append(rec("a/run01"))
    assert [json.loads(x)["key"] for x in lines(path)] == ["a/run00", "a/run01"]


def test_valid_last_line_without_newline_is_kept(tmp_path):
    path = tmp_path / "episodes.jsonl"
    path.write_text(json.dumps(rec("a/run00")))  # complete, only the newline is missing
    log = EpisodeLog(tmp_path)
    assert [r["key"] for r in log.load()] == ["a/run00"]
    log.append(rec("a/run01"))
    assert [json.loads(x)["key"] for x in lines(path)] == ["a/run00", "a/run01"]


def test_corrupt_middle_line_and_duplicates(tmp_path):
    path = tmp_path / "episodes.jsonl"
    first = rec("a/run00", wall_time_s=1.0)
    dup = rec("a/run00", wall_time_s=99.0)
    other = rec("a/run01")
    path.write_text("\n".join([json.dumps(first), "{not json", json.dumps(dup), json.dumps(other), ""]))
    log = EpisodeLog(tmp_path)
    with pytest.warns(RuntimeWarning) as caught:
        loaded = log.load()
    msgs = " | ".join(str(w.message) for w in caught)
    assert "line 2" in msgs and "a/run00" in msgs
    assert loaded == [first, other]  # first of the duplicate key wins
    log.append(rec("a/run02"))
    keys = [json.loads(x)["key"] for x in lines(path)]
    assert keys == ["a/run00", "a/run01", "a/run02"]


def test_unserialisable_record_never_reaches_file(tmp_path):
    log = EpisodeLog(tmp_path)
    log.append(rec("a/run00"))
    with pytest.raises(TypeError):
        log.append(rec("a/run01", attempt_log=[object()]))
    assert EpisodeLog(tmp_path).done_keys() == {"a/run00"}
    log.append(rec("a/run01"))  # the failed append left no trace
    assert len(lines(tmp_path / "episodes.jsonl")) == 2


# ----------------------------------------------------------------------------- meta / summary
META = {
    "task": "pick",
    "split": "seen",
    "policy": "oracle",
    "proposer": "gt",
    "runs": 15,
    "seed": 1234,
    "code_version": "abc123",
    "cases": ("pick_seen_00", "pick_seen_01"),
}


def test_meta_written_then_matches(tmp_path):
    log = EpisodeLog(tmp_path / "r")
    stored = log.check_or_write_meta(META)
    assert json.loads((tmp_path / "r" / "meta.json").read_text()) == stored
    assert stored["cases"] == ["pick_seen_00", "pick_seen_01"]
    # same configuration (tuple vs list does not matter) -> fine
    EpisodeLog(tmp_path / "r").check_or_write_meta(dict(META, cases=list(META["cases"])))


def test_meta_mismatch_raises_naming_keys(tmp_path):
    EpisodeLog(tmp_path).check_or_write_meta(META)
    other = dict(META, policy="random", seed=7)
    with pytest.raises(ValueError) as ei:
        EpisodeLog(tmp_path).check_or_write_meta(other)
    msg = str(ei.value)
    assert "policy" in msg and "seed" in msg and "different configuration" in msg
    assert "split" not in msg.split("differing keys:")[1].split(")")[0]
    # an added key differs too
    with pytest.raises(ValueError, match="extra"):
        EpisodeLog(tmp_path).check_or_write_meta(dict(META, extra=1))
    # ignored keys are not compared; the stored meta is left alone
    EpisodeLog(tmp_path).check_or_write_meta(dict(META, code_version="zzz"), ignore=["code_version"])
    assert EpisodeLog(tmp_path).read_meta()["code_version"] == "abc123"


def test_write_summary_atomic(tmp_path):
    p = write_summary(tmp_path / "o", {"success_rate": 0.5, "cases": {}})
    assert p.name == "summary.json" and read_summary(tmp_path / "o")["success_rate"] == 0.5
    write_summary(tmp_path / "o", {"success_rate": 0.75})
    assert read_summary(tmp_path / "o") == {"success_rate": 0.75}
    assert sorted(os.listdir(tmp_path / "o")) == ["summary.json"]  # no temp file left


# ----------------------------------------------------------------------------- executors
def square_job(job):
    """top-level, so spawned / forkserver workers can unpickle it"""
    time.sleep(job.payload.get("sleep", 0.0))
    if job.payload.get("fail"):
        raise RuntimeError("boom")
    return {"key": job.key, "value": job.payload["x"] ** 2, "pid": os.getpid()}


_INIT_PID = None


def _init_worker(tag):
    global _INIT_PID
    _INIT_PID = (tag, os.getpid())


def pid_of_init(job):
    return {"key": job.key, "init": _INIT_PID, "pid": os.getpid()}


def _jobs(n, **extra):
    return [Job(f"j{i:02d}", {"x": i, **extra}) for i in range(n)]


def test_job_is_frozen():
    j = Job("a", {"x": 1})
    with pytest.raises(AttributeError):
        j.key = "b"


def test_in_process_executor_in_order():
    ex = InProcessExecutor()
    assert isinstance(ex, Executor)
    out = list(ex.map_unordered(square_job, _jobs(5)))
    assert [r["key"] for r in out] == [f"j{i:02d}" for i in range(5)]
    assert [r["value"] for r in out] == [0, 1, 4, 9, 16]


def test_in_process_executor_error_names_key():
    jobs = _jobs(3) + [Job("bad/run07", {"x": 0, "fail": True})]
    it = InProcessExecutor().map_unordered(square_job, jobs)
    got = [next(it) for _ in range(3)]  # results before the failing job are yielded
    assert [r["value"] for r in got] == [0, 1, 4]
    with pytest.raises(JobError, match="bad/run07") as ei:
        next(it)
    assert isinstance(ei.value.__cause__, RuntimeError) and ei.value.key == "bad/run07"


def test_local_process_executor_yields_all():
    ex = LocalProcessExecutor(workers=2)
    assert isinstance(ex, Executor)
    out = list(ex.map_unordered(square_job, _jobs(8)))
    assert sorted(r["key"] for r in out) == [f"j{i:02d}" for i in range(8)]
    assert {r["key"]: r["value"] for r in out} == {f"j{i:02d}": i * i for i in range(8)}
    assert os.getpid() not in {r["pid"] for r in out}
    assert list(ex.map_unordered(square_job, [])) == []


def test_local_process_executor_initializer_runs_in_each_worker():
    ex = LocalProcessExecutor(workers=2, initializer=_init_worker, initargs=("sim",))
    out = list(ex.map_unordered(pid_of_init, _jobs(4, sleep=0.05)))
    for r in out:
        assert r["init"] == ("sim", r["pid"])


def test_local_process_executor_error_names_key():
    jobs = _jobs(2) + [Job("pick_seen_03/run07", {"x": 0, "fail": True})]
    with pytest.raises(JobError, match="pick_seen_03/run07") as ei:
        list(LocalProcessExecutor(workers=2).map_unordered(square_job, jobs))
    assert "boom" in str(ei.value)


def test_kept_open_pool_serves_successive_calls_and_survives_a_failed_one():
    ex = LocalProcessExecutor(workers=2)
    a, b = ({r["pid"] for r in ex.map_unordered(square_job, _jobs(4, sleep=0.05))} for _ in range(2))
    assert not a & b  # without kept_open every call starts its own workers
    with ex.kept_open():
        first = {r["pid"] for r in ex.map_unordered(square_job, _jobs(4, sleep=0.05))}
        second = {r["pid"] for r in ex.map_unordered(square_job, _jobs(4, sleep=0.05))}
        assert len(first | second) <= 2  # the same (at most two) worker processes for both calls
        with pytest.raises(JobError, match="bad"):
            list(ex.map_unordered(square_job, [Job("bad", {"x": 0, "fail": True})]))
        after = list(ex.map_unordered(square_job, _jobs(3)))  # a fresh pool after the failure
        assert sorted(r["value"] for r in after) == [0, 1, 4] and not ({r["pid"] for r in after} & first)
    assert ex._kept is None  # shut down at the end of the block


def test_local_process_executor_abandoned_iteration_shuts_down():
    ex = LocalProcessExecutor(workers=2)
    it = ex.map_unordered(square_job, _jobs(6, sleep=0.2))
    first = next(it)
    assert first["key"].startswith("j")
    t0 = time.monotonic()
    it.close()  # as on KeyboardInterrupt in the consumer: cancel the rest, stop the workers
    assert time.monotonic() - t0 < 5.0
