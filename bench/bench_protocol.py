"""The whole A² protocol with the oracle: every task × split, 15 runs per case, 855 episodes (target ≤ 10 min).

By default runs it as the user would, in one process: ``graspenvs-eval matrix --policies oracle
--proposers diffusion --runs 15 --workers W --out OUT`` (one kept pool of workers for the six cells),
and prints each cell's time from the matrix's progress lines. ``--separate`` instead runs
``graspenvs-eval --task T --split S --policy oracle ...`` once per cell (six processes, each starting
its own workers), the way this bench timed it before. Pick (10 + 5 cases), place (20 + 10) and
pick-n-place (8 + 4). ``--out`` keeps the records (an existing folder resumes, so time a fresh one).
Before / after in one run:
``.venv/bin/python bench/compare_revisions.py --base REV bench/bench_protocol.py --out /tmp/p``
(records under ``/tmp/p/base`` and ``/tmp/p/working-tree``).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CELLS = [(task, split) for task in ("pick", "place", "pickplace") for split in ("seen", "unseen")]
MATRIX_CELL_LINE = re.compile(r"\[matrix (\d+)/(\d+)\] (\S+)\s+\((\d+) s so far\)")


def run_matrix(root: Path, runs: int, workers: int, verbose: bool) -> float:
    """One ``graspenvs-eval matrix`` process over the six oracle cells; prints each finished cell's time."""
    cmd = [sys.executable, "-m", "eval.cli", "matrix", "--out", str(root), "--runs", str(runs),
           "--workers", str(workers), "--policies", "oracle", "--proposers", "diffusion"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    previous: tuple[str, float] | None = None
    assert proc.stderr is not None
    for line in proc.stderr:
        if verbose:
            sys.stderr.write(line)
        if m := MATRIX_CELL_LINE.search(line):
            now = time.perf_counter() - t0
            if previous:
                print(f"{previous[0]:34s}: {now - previous[1]:6.1f} s", flush=True)
            previous = (m.group(3), now)
    if proc.wait() != 0:
        raise SystemExit(f"graspenvs-eval matrix failed (exit {proc.returncode}); --verbose shows its output")
    total = time.perf_counter() - t0
    if previous:
        print(f"{previous[0]:34s}: {total - previous[1]:6.1f} s (and the table)", flush=True)
    return total


def run_separate(root: Path, runs: int, workers: int, verbose: bool) -> float:
    """Six ``graspenvs-eval`` processes, one per task × split; prints each one's time."""
    total = 0.0
    for task, split in CELLS:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "eval.cli", "--task", task, "--split", split, "--policy", "oracle",
                        "--runs", str(runs), "--workers", str(workers), "--out", str(root / f"{task}_{split}")],
                       check=True, stdout=subprocess.DEVNULL, stderr=None if verbose else subprocess.DEVNULL)
        dt = time.perf_counter() - t0
        total += dt
        print(f"{task:9s} {split:6s}: {dt:6.1f} s", flush=True)
    return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=None, help="results folder (default: a temporary one)")
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--separate", action="store_true",
                    help="one graspenvs-eval process per task × split instead of one matrix")
    ap.add_argument("--verbose", action="store_true", help="show the evaluation's progress output")
    args = ap.parse_args()
    root = Path(args.out or tempfile.mkdtemp(prefix="graspenvs-protocol-"))
    root = root / os.environ.get("GRASPENVS_BENCH_LABEL", "")  # "base" / "working-tree" from compare_revisions
    run = run_separate if args.separate else run_matrix
    total = run(root, args.runs, args.workers, args.verbose)
    how = "six separate processes" if args.separate else "one matrix"
    print(f"whole protocol ({how}): {total:.0f} s = {total / 60:.1f} min "
          f"({args.workers} workers, {args.runs} runs per case; target ≤ 10 min)")
    dirs = ([root / f"{t}_{s}" for t, s in CELLS] if args.separate
            else sorted(p for p in root.iterdir() if (p / "summary.json").exists()))
    subprocess.run([sys.executable, "-m", "eval.cli", "table", *map(str, dirs), "--ci"], check=True)


if __name__ == "__main__":
    main()
