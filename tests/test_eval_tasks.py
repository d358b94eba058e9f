"""The CLI for the place tasks, and the A² Table-4 summary across result dirs."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from eval.table import table4, table4_cell, table4_columns, table4_rows

CLI = [sys.executable, "-m", "eval.cli"]


def _run(args, timeout=600):
    return subprocess.run(CLI + args, capture_output=True, text=True, timeout=timeout, check=False)


@pytest.fixture(scope="module")
def place_result(tmp_path_factory):
    out = tmp_path_factory.mktemp("res") / "place_seen_oracle"
    done = _run(["--task", "place", "--split", "seen", "--policy", "oracle", "--max-cases", "2", "--runs", "1",
                 "--camera-size", "64", "--out", str(out)])
    assert done.returncode == 0, done.stderr[-2000:]
    return out, done


def test_place_eval_writes_place_records(place_result):
    out, done = place_result
    recs = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()]
    assert len(recs) == 2 and all(r["task"] == "place" and r["attempts"] == 1 for r in recs)
    assert all(r["grasp_attempts"] == 0 and r["verdict"] is not None and r["relation"] for r in recs)
    entries = [a for r in recs for a in r["attempt_log"]]  # one place entry per episode, no grasp fields
    assert len(entries) == 2 and all(a["phase"] == "place" and "lifted_object" not in a and "success" in a
                                     for a in entries)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["grasp_success_rate"] is None and summary["declutter_rate"] is None
    assert summary["planning_steps_all"] == 1.0
    assert "place / seen" in done.stdout


def test_table_prints_the_a2_layout(place_result, tmp_path):
    out, _ = place_result
    done = _run(["table", str(out), "--ci"])
    assert done.returncode == 0, done.stderr
    assert "place" in done.stdout and "oracle" in done.stdout and "seen" in done.stdout
    assert "place candidates" in done.stdout and "antipodal" not in done.stdout  # no grasp proposer in a place
    missing = _run(["table", str(tmp_path / "nope")])
    assert missing.returncode == 2 and "does not exist" in missing.stderr
    (tmp_path / "empty").mkdir()
    empty = _run(["table", str(tmp_path / "empty")])
    assert empty.returncode == 2 and "has no episodes.jsonl" in empty.stderr
    twice = _run(["table", str(out), str(out)])
    assert twice.returncode == 2 and "two result dirs" in twice.stderr


def test_table4_cells():
    pick = {"task": "pick", "policy": "oracle", "proposer": "antipodal", "split": "seen", "success_rate": 0.9,
            "success_ci95": [0.8, 0.95], "planning_steps_success": 2.5}
    place = {**pick, "task": "place", "split": "unseen"}
    assert table4_cell(pick) == "90.0% / 2.50"
    assert table4_cell(place) == "90.0%"
    assert table4_cell(pick, with_ci=True) == "90.0% [80.0, 95.0] / 2.50"
    assert table4([pick, place]).row_count == 2
    novel = {**place, "split": "val-novel", "success_rate": 0.5}
    assert table4_columns([pick, novel])[3:] == ("seen", "unseen", "val-novel")
    assert table4_rows([place, novel])[0][3:] == ["", "90.0%", "50.0%"]
    with pytest.raises(ValueError, match="two result dirs"):
        table4([pick, pick])
