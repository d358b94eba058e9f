"""Faults a long evaluation meets: a worker killed mid-episode, Ctrl-C, a full disk, corrupt files.

Each ends in a clear message and loses nothing: the episodes finished so far stay in
``episodes.jsonl`` and re-running the same command runs exactly the missing ones.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from eval.records import EpisodeLog

CLI = [sys.executable, "-m", "eval.cli"]
ARGS = ["--task", "pick", "--split", "seen", "--policy", "random", "--max-cases", "1", "--camera-size", "48"]


def _keys(out: Path) -> list[str]:
    return [json.loads(line)["key"] for line in (out / "episodes.jsonl").read_text().splitlines() if line.strip()]


def _children(pid: int) -> list[int]:
    kids: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        kids += [int(c) for c in (task / "children").read_text().split()]
    return kids


def _start_and_wait_for_first_episode(cmd: list[str], out: Path) -> subprocess.Popen:
    # A shell starts background jobs with SIGINT ignored, an ignored signal stays ignored across exec,
    # and Python then installs no KeyboardInterrupt handler. Give the evaluation the SIGINT a terminal
    # would: while a handler is installed here, the child starts with the default disposition.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
    finally:
        signal.signal(signal.SIGINT, previous)
    deadline = time.time() + 240
    while time.time() < deadline:
        f = out / "episodes.jsonl"
        if f.exists() and f.read_text().count("\n") >= 1:
            return proc
        if proc.poll() is not None:
            pytest.fail(f"evaluation exited before its first episode: {proc.stderr.read()[-2000:]}")
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)
    pytest.fail("no episode finished within 240 s")


def _resume_completes(cmd: list[str], out: Path, first: list[str], runs: int) -> None:
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    keys = _keys(out)
    assert sorted(keys) == [f"pick_seen_00/run{r:02d}" for r in range(runs)]  # each exactly once
    assert keys[: len(first)] == first  # what was finished before the fault is kept, not re-run


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc to find the workers")
def test_killed_worker_is_reported_and_resume_runs_only_the_missing_episodes(tmp_path):
    out = tmp_path / "res"
    cmd = CLI + ARGS + ["--runs", "6", "--workers", "2", "--out", str(out)]
    proc = _start_and_wait_for_first_episode(cmd, out)
    try:
        # main → forkserver → the two pool workers (the forkserver's children)
        workers = [w for c in _children(proc.pid) for w in _children(c)]
        assert workers, "no worker processes found"
        os.kill(workers[0], signal.SIGKILL)  # like an OOM kill of one simulator
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1
    assert "worker process died" in err and "re-run the same command to resume" in err
    first = _keys(out)
    assert 1 <= len(first) < 6
    _resume_completes(cmd, out, first, 6)


def test_ctrl_c_keeps_records_exits_non_zero_and_resume_completes(tmp_path):
    out = tmp_path / "res"
    cmd = CLI + ARGS + ["--runs", "4", "--out", str(out)]
    proc = _start_and_wait_for_first_episode(cmd, out)
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "re-run the same command to resume" in err
    first = _keys(out)
    assert 1 <= len(first) < 4
    _resume_completes(cmd, out, first, 4)


def test_disk_full_while_appending_counts_no_half_record(tmp_path, monkeypatch):
    log = EpisodeLog(tmp_path / "res")
    log.append({"key": "a", "success": True})
    real_open = open

    class FullDisk:
        """A file whose write gets half the line onto the disk, then fails with ENOSPC."""

        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

        def write(self, text):
            self.f.write(text[: len(text) // 2])
            self.f.flush()
            raise OSError(errno.ENOSPC, "No space left on device")

    def opener(path, mode="r", *args, **kwargs):
        f = real_open(path, mode, *args, **kwargs)
        return FullDisk(f) if "a" in mode else f

    monkeypatch.setattr("builtins.open", opener)
    with pytest.raises(OSError, match="No space left"):
        log.append({"key": "b", "success": False})
    monkeypatch.undo()
    assert log.done_keys() == {"a"}  # the half-written record is not counted ...
    with pytest.warns(RuntimeWarning, match="corrupt last line"):
        reread = EpisodeLog(tmp_path / "res").load()
    assert [r["key"] for r in reread] == ["a"]  # ... nor read back
    log2 = EpisodeLog(tmp_path / "res")
    log2.append({"key": "b", "success": False})  # and the next append repairs the file
    assert [json.loads(x)["key"] for x in (tmp_path / "res" / "episodes.jsonl").read_text().splitlines()] == ["a", "b"]


def test_corrupt_meta_json_is_a_clear_error(tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    (out / "meta.json").write_text('{"task": "pick", "poli')
    done = subprocess.run(CLI + ARGS + ["--runs", "1", "--out", str(out)], capture_output=True, text=True,
                          timeout=300, check=False)
    assert done.returncode == 2
    assert "meta.json is corrupt" in done.stderr and "delete the folder" in done.stderr
    assert "Traceback" not in done.stderr


def test_corrupt_or_truncated_case_file_is_a_clear_error(tmp_path, monkeypatch):
    from graspenvs import cases

    good = cases.case_file("pick", "seen").read_text()
    for text in (good[: len(good) // 2], "[]", '{"cases": [{"object_ids": 3}]}'):
        bad = tmp_path / "pick_seen.json"
        bad.write_text(text)
        with pytest.raises(ValueError, match=r"case file .*pick_seen.json is corrupt.*make-cases .*--out"):
            cases.load_cases("pick", "seen", tmp_path)  # a make-cases folder: make it again
        monkeypatch.setattr(cases, "CASES_DIR", tmp_path)
        with pytest.raises(ValueError, match=r"case file .*pick_seen.json is corrupt.*git checkout.*reinstall"):
            cases.load_cases("pick", "seen")           # the shipped file: restore it
    bad.unlink()
    with pytest.raises(FileNotFoundError, match="reinstall graspenvs"):
        cases.load_cases("pick", "seen")


def test_data_generation_workers_share_the_evaluation_executor():
    """Data generation (diffusion, evaluator, BC) maps its worker chunks through LocalProcessExecutor:
    results of every process come back, and a failing chunk is a JobError naming it."""
    from graspenvs.executor import JobError, map_workers

    assert sorted(map_workers(list, [(0, 5), (1, 7)], processes=2)) == [0, 1, 5, 7]
    with pytest.raises(JobError, match=r"job \d \(worker \d\)"):
        map_workers(int, [(0, "a"), (1, "b")])


def test_an_error_after_ctrl_c_counts_as_the_interruption():
    """A Ctrl-C that lands inside a simulator or torch call can come back as another exception, which
    the executor wraps in JobError; the watch says the run was interrupted all the same."""
    from graspenvs.executor import CtrlCWatch, InProcessExecutor, Job, JobError

    def job(_):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
        except KeyboardInterrupt:
            raise RuntimeError("interrupted inside a C call") from None
        return {}

    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(JobError), CtrlCWatch() as watch:
        list(InProcessExecutor().map_unordered(job, [Job("a", {})]))
    assert watch.seen
    with CtrlCWatch() as quiet:
        pass
    assert not quiet.seen and signal.getsignal(signal.SIGINT) is before
