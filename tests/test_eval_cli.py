"""The rollout-evaluation CLI end to end: results table, files, and resume after a killed run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

CLI = [sys.executable, "-m", "eval.cli"]
ARGS = ["--task", "pick", "--split", "seen", "--policy", "oracle", "--max-cases", "1",
        "--camera-size", "64"]


def _records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines() if line.strip()]


def test_killed_run_resumes_without_losing_or_repeating_episodes(tmp_path):
    out = tmp_path / "res"
    cmd = CLI + ARGS + ["--runs", "3", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 240
    try:
        while time.time() < deadline:
            f = out / "episodes.jsonl"
            if f.exists() and f.read_text().count("\n") >= 1:
                break
            if proc.poll() is not None:
                pytest.fail("evaluation exited before the first episode was written")
            time.sleep(0.2)
        else:
            pytest.fail("no episode finished within 240 s")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # a hard kill, like an OOM kill or a lost machine
        proc.wait()
    first = _records(out)
    assert 1 <= len(first) < 3
    # a half-written line from the kill must not break the resume
    with open(out / "episodes.jsonl", "a") as f:
        f.write('{"key": "pick_seen_00/run0')
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    recs = _records(out)
    assert sorted(r["key"] for r in recs) == [f"pick_seen_00/run{r:02d}" for r in range(3)]
    assert recs[: len(first)] == first  # finished episodes are kept verbatim, not re-run
    summary = json.loads((out / "summary.json").read_text())
    for key in ("success_rate", "success_ci95", "planning_steps_success", "planning_steps_all",
                "grasp_success_rate", "declutter_rate", "cases"):
        assert key in summary
    assert summary["episodes"] == 3 and "pick_seen_00" in summary["cases"]
    assert "overall" in done.stdout and "success [95% CI]" in done.stdout
    assert summary["successes"] == sum(r["success"] for r in recs)
    # more runs per case later (3 → 4, as a 3-run Table 4 grows to 15): only the new run is added
    more = subprocess.run(cmd[:-4] + ["--runs", "4", "--out", str(out)], capture_output=True, text=True,
                          timeout=600, check=False)
    assert more.returncode == 0, more.stderr[-2000:]
    grown = _records(out)
    assert grown[:3] == recs and [r["key"] for r in grown[3:]] == ["pick_seen_00/run03"]
    assert json.loads((out / "meta.json").read_text())["runs"] == 4
    assert json.loads((out / "summary.json").read_text())["episodes"] == 4


def test_resume_with_other_settings_is_refused(tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    (out / "meta.json").write_text(json.dumps({"task": "pick", "policy": "random"}))
    done = subprocess.run(CLI + ARGS + ["--runs", "1", "--out", str(out)], capture_output=True, text=True, check=False,
                          timeout=300)
    assert done.returncode != 0 and "policy" in done.stderr


def test_catalogue_command_prints_both_splits():
    done = subprocess.run(CLI + ["catalogue"], capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0
    assert "red mug" in done.stdout and "unseen" in done.stdout


def test_fresh_random_scenes_mode(tmp_path):
    out = tmp_path / "fresh"
    cmd = CLI + ["--task", "pick", "--episodes", "2", "--seed", "5", "--num-objects", "4", "--policy", "random",
                 "--camera-size", "48", "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    recs = _records(out)
    assert [r["seed"] for r in recs] == [5, 6] and all(r["objects_initial"] <= 4 for r in recs)
    assert all(r["case_id"] == "random_seen" and r["policy"] == "random" for r in recs)


def test_diffusion_proposer_runs_through_the_cli_with_knob_overrides(tmp_path):
    """``--set`` reaches the workers' proposer (K = 5 proposals at most) and lands in meta.json."""
    out = tmp_path / "diff"
    cmd = CLI + ["--task", "pick", "--split", "seen", "--policy", "oracle", "--proposer", "diffusion",
                 "--max-cases", "1", "--runs", "1", "--out", str(out), "--set", "num_grasps=5",
                 "--set", "refiner.generations=1"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "proposer diffusion --set num_grasps=5 --set refiner.generations=1" in done.stdout
    (rec,) = _records(out)
    assert rec["proposer"] == "diffusion" and rec["attempts"] >= 1
    assert all(0 < a["num_proposals"] <= 5 for a in rec["attempt_log"])
    assert json.loads((out / "summary.json").read_text())["episodes"] == 1
    sets = {"num_grasps": 5, "refiner.generations": 1}
    assert json.loads((out / "meta.json").read_text())["proposer_set"] == sets


def test_matrix_cells_name_each_run_and_place_runs_once_per_policy():
    from eval.matrix import cells

    got = cells(["pick", "place"], ["seen"], ["a2", "random"], ["antipodal", "diffusion"])
    assert [c[-1] for c in got] == ["pick_seen_a2_antipodal", "pick_seen_a2_diffusion", "pick_seen_random_antipodal",
                                    "pick_seen_random_diffusion", "place_seen_a2_place", "place_seen_random_place"]
    # pick has no val-novel cases (only place clauses are reworded): no cell for it
    got = cells(["pick", "pickplace"], ["val-novel"], ["a2"], ["diffusion"])
    assert [c[-1] for c in got] == ["pickplace_val-novel_a2_diffusion"]


def test_matrix_command_writes_every_cell_and_the_table(tmp_path):
    out = tmp_path / "t4"
    cmd = CLI + ["matrix", "--tasks", "pick", "place", "--splits", "seen", "--policies", "a2", "random",
                 "--proposers", "antipodal", "--runs", "1", "--max-cases", "1", "--workers", "1", "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    for name in ("pick_seen_a2_antipodal", "pick_seen_random_antipodal", "place_seen_a2_place", "place_seen_random_place"):
        (rec,) = _records(out / name)
        assert rec["policy"] in ("a2", "random")
    text = (out / "table4.md").read_text()
    header, table = text.split("\n\n", 1)
    assert "- code: commit " in header or "- code: graspenvs " in header
    assert "- command: `graspenvs-eval matrix --tasks pick place" in header and "- 1 runs per case" in header
    table = table.splitlines()
    assert table[0].startswith("| task | policy | proposer | seen | unseen |") and len(table) == 2 + 4
    assert any("| place | a2 | place candidates |" in line for line in table)
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)  # resumes: nothing to run
    assert again.returncode == 0 and "0 to run" in again.stderr
    assert "4 of 4 cells were complete before this invocation" in (out / "table4.md").read_text()
    # a second run per case: every cell grows (the first runs kept), none counts as complete before
    grow = [*cmd[: cmd.index("--runs")], "--runs", "2", *cmd[cmd.index("--runs") + 2:]]
    grown = subprocess.run(grow, capture_output=True, text=True, timeout=600, check=False)
    assert grown.returncode == 0, grown.stderr[-2000:]
    assert [len(_records(out / name)) for name in ("pick_seen_a2_antipodal", "place_seen_random_place")] == [2, 2]
    text = (out / "table4.md").read_text()
    assert "- 2 runs per case" in text and "complete before this invocation" not in text
    # read back with fewer runs: the table holds each cell's first run only, not every record it keeps
    fewer = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    assert fewer.returncode == 0, fewer.stderr[-2000:]
    assert "- 1 runs per case, 4 cells, 4 episodes" in (out / "table4.md").read_text()
