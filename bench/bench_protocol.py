"""The whole A² protocol with the oracle: every task × split, 15 runs per case, 855 episodes (target ≤ 10 min).

Runs ``graspenvs-eval --task T --split S --policy oracle --runs 15 --workers W --out OUT/T_S`` for
pick (10 + 5 cases), place (20 + 10) and pick-n-place (8 + 4) one after the other, times each, then
prints the Table-4 summary of the six result folders. ``--out`` keeps the records (an existing folder
resumes, so time a fresh one). Before / after in one run:
``.venv/bin/python bench/compare_revisions.py --base REV bench/bench_protocol.py --out /tmp/p``
(records under ``/tmp/p/base`` and ``/tmp/p/working-tree``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CELLS = [(task, split) for task in ("pick", "place", "pickplace") for split in ("seen", "unseen")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=None, help="folder for the six result folders (default: a temporary one)")
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--verbose", action="store_true", help="show the evaluation's progress bars")
    args = ap.parse_args()
    root = Path(args.out or tempfile.mkdtemp(prefix="graspenvs-protocol-"))
    root = root / os.environ.get("GRASPENVS_BENCH_LABEL", "")  # "base" / "working-tree" from compare_revisions
    times: dict[tuple[str, str], float] = {}
    for task, split in CELLS:
        out = root / f"{task}_{split}"
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "eval.cli", "--task", task, "--split", split, "--policy", "oracle",
                        "--runs", str(args.runs), "--workers", str(args.workers), "--out", str(out)],
                       check=True, stdout=subprocess.DEVNULL, stderr=None if args.verbose else subprocess.DEVNULL)
        times[task, split] = time.perf_counter() - t0
        print(f"{task:9s} {split:6s}: {times[task, split]:6.1f} s", flush=True)
    print(f"whole protocol: {sum(times.values()):.0f} s = {sum(times.values()) / 60:.1f} min "
          f"({args.workers} workers, {args.runs} runs per case; target ≤ 10 min)")
    subprocess.run([sys.executable, "-m", "eval.cli", "table", *(str(root / f"{t}_{s}") for t, s in CELLS), "--ci"],
                   check=True)


if __name__ == "__main__":
    main()
