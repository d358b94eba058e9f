"""`graspenvs-eval report`: plots and Markdown from result directories, clear errors on bad input."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from eval.cli import main
from eval.metrics import summarise
from eval.records import EpisodeLog
from eval.report import PLOTS, ReportError, load_result, write_report
from eval.table import fmt_rate_ci


def _episode(case: str, run: int, success: bool, reasons: list[str], policy: str = "oracle") -> dict:
    """An episode record in the documented layout (eval.records); ``reasons`` per attempt, "" = lifted
    something (the last lifted object is the target when ``success``)."""
    log = []
    for k, reason in enumerate(reasons, start=1):
        lifted = -1 if reason else k
        log.append({"attempt": k, "num_proposals": 10, "chosen": 0, "chosen_object": k, "lifted_object": lifted,
                    "lifted_is_target": bool(success and k == len(reasons) and not reason),
                    "failure_reason": reason, "propose_s": 0.1, "primitive_s": 0.2})
    return {"key": f"{case}/run{run:02d}", "task": "pick", "split": "seen", "case_id": case, "run": run,
            "seed": 1234 + run, "policy": policy, "proposer": "antipodal", "success": success,
            "attempts": len(reasons), "grasp_successes": sum(1 for r in reasons if not r), "objects_initial": 15,
            "objects_removed": sum(1 for r in reasons if not r),
            "termination": "success" if success else "max_attempts", "wall_time_s": 1.5,
            "instruction": "give me the red mug", "attempt_log": log}


def _result_dir(path: Path, policy: str, episodes: list[dict]) -> Path:
    log = EpisodeLog(path)
    log.check_or_write_meta({"task": "pick", "split": "seen", "policy": policy, "proposer": "antipodal",
                             "runs": 3, "seed": 1234})
    log.extend({**e, "policy": policy} for e in episodes)
    return path


@pytest.fixture
def two_results(tmp_path):
    a = _result_dir(tmp_path / "oracle", "oracle", [
        _episode("pick_seen_00", 0, True, [""]), _episode("pick_seen_00", 1, True, ["collision", ""]),
        _episode("pick_seen_01", 0, True, ["", ""]), _episode("pick_seen_01", 1, True, [""])])
    b = _result_dir(tmp_path / "random", "random", [
        _episode("pick_seen_00", 0, False, ["unreachable"] * 4 + ["", "", "empty", "slipped"]),
        _episode("pick_seen_00", 1, True, ["", "collision", ""]),
        _episode("pick_seen_01", 0, False, ["collision"] * 8), _episode("pick_seen_01", 1, True, [""])])
    return a, b


def test_report_writes_plots_and_markdown_that_references_them(two_results, tmp_path):
    md_path = write_report(two_results, tmp_path / "report")
    md = md_path.read_text()
    for name in PLOTS:
        png = md_path.parent / name
        with Image.open(png) as im:
            assert im.format == "PNG" and im.size[0] > 300 and im.size[1] > 150
        assert f"]({name})" in md, f"report.md does not show {name}"
    # the numbers are the metrics' own, for both results side by side
    for d in two_results:
        s = summarise(EpisodeLog(d).load())
        assert fmt_rate_ci(s["success_rate"], s["success_ci95"]) in md
    assert "oracle / antipodal" in md and "random / antipodal" in md
    rows = {line.split("|")[1].strip(): line for line in md.splitlines() if line.startswith("| pick_seen_0")}
    assert set(rows) == {"pick_seen_00", "pick_seen_01"}
    assert "(2/2)" in rows["pick_seen_00"] and "(1/2)" in rows["pick_seen_00"]
    row = re.compile(r"^\| (\w[\w ()-]*) \| (\d+) \| \d+ \|$", re.MULTILINE)  # reason | oracle | random
    reasons = {m.group(1): m.group(2) for m in row.finditer(md)}
    assert reasons["collision"] == "1" and reasons["unreachable"] == "0"  # oracle column
    assert "lifted a non-target (removed)" in reasons


def test_same_configuration_twice_is_told_apart_by_folder(tmp_path):
    eps = [_episode("pick_seen_00", 0, True, [""])]
    a = _result_dir(tmp_path / "first", "oracle", eps)
    b = _result_dir(tmp_path / "second", "oracle", eps)
    md = write_report([a, b], tmp_path / "rep").read_text()
    assert "oracle / antipodal [first]" in md and "oracle / antipodal [second]" in md


def test_bad_inputs_give_clear_errors(tmp_path, capsys):
    with pytest.raises(ReportError, match="does not exist"):
        load_result(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReportError, match="has no episodes.jsonl"):
        load_result(tmp_path / "empty")
    (tmp_path / "blank").mkdir()
    (tmp_path / "blank" / "episodes.jsonl").write_text("")
    with pytest.raises(ReportError, match="holds no episode records"):
        load_result(tmp_path / "blank")
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(ReportError, match="is not a directory"):
        load_result(tmp_path / "file.txt")
    assert main(["report", str(tmp_path / "nope"), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "error" in err and "nope" in err and "does not exist" in err
    assert not (tmp_path / "r").exists()  # nothing half-written


def test_eval_with_record_and_video_in_worker_processes_then_report(tmp_path):
    """The CLI end to end: observers built inside 2 worker processes from plain config, then a report."""
    out, rec, vid = tmp_path / "res", tmp_path / "rec", tmp_path / "vid"
    cmd = [sys.executable, "-m", "eval.cli", "--task", "pick", "--episodes", "2", "--seed", "11", "--num-objects",
           "4", "--policy", "oracle", "--camera-size", "32", "--workers", "2", "--record", str(rec),
           "--video", str(vid), "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=400, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    keys = [json.loads(line)["key"] for line in (out / "episodes.jsonl").read_text().splitlines()]
    stems = sorted(k.replace("/", "__") for k in keys)
    assert sorted(p.stem for p in rec.glob("*.rrd")) == stems
    assert sorted(p.stem for p in vid.glob("*.mp4")) == stems
    meta = json.loads((out / "meta.json").read_text())
    assert "record_dir" not in json.dumps(meta) and "render_mode" not in json.dumps(meta)  # resumable either way
    assert main(["report", str(out), "--out", str(tmp_path / "rep")]) == 0
    assert all((tmp_path / "rep" / name).exists() for name in PLOTS)


def test_compare_pairs_episodes_by_case_and_seed(two_results, tmp_path, capsys):
    from eval.compare import paired

    a, b = two_results
    EpisodeLog(a).extend([{**_episode("pick_seen_02", 0, True, [""]), "policy": "oracle"}])   # only in A
    s = paired(a, b)
    assert s["pairs"] == 4 and s["unpaired"] == 1
    assert (s["only_a"], s["only_b"]) == (2, 0) and s["p_success"] == pytest.approx(0.5)    # exact binomial
    assert s["steps_all_diff"] == pytest.approx(((1 - 8) + (2 - 3) + (2 - 8) + (1 - 1)) / 4)
    assert s["steps_success_b"] == pytest.approx(2.0)                                      # 3 and 1 attempts
    same = paired(b, b)
    assert same["only_a"] == same["only_b"] == 0 and same["p_success"] == 1.0 and same["p_steps"] == 1.0
    assert main(["compare", str(a), str(b)]) == 0
    assert "only A: 2, only B: 0" in capsys.readouterr().out
    other = _result_dir(tmp_path / "other", "random", [{**_episode("pick_seen_00", 0, True, [""]), "seed": 99}])
    assert main(["compare", str(a), str(other)]) == 2
    assert "share no (case, seed)" in capsys.readouterr().err
