"""Time of the full seen pick benchmark (10 cases × 15 runs; target ≤ 10 min) through the CLI.

Run: ``.venv/bin/python bench/bench_pick_benchmark.py [--workers 2] [--policy oracle]``
Writes its results to a fresh temporary directory, so nothing is resumed.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--policy", default="oracle")
    ap.add_argument("--runs", type=int, default=15)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "eval.cli", "--task", "pick", "--split", "seen", "--policy",
                        args.policy, "--runs", str(args.runs), "--workers", str(args.workers), "--out", out],
                       check=True)
        dt = time.perf_counter() - t0
    print(f"full seen pick benchmark ({args.runs} runs/case, {args.workers} workers): {dt / 60:.1f} min "
          f"(target ≤ 10 min)")


if __name__ == "__main__":
    main()
