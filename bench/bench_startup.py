"""Start-up: from process start to the first episode's first decision, against one later episode's time.

Runs ``graspenvs-eval --task pick --policy oracle --episodes N`` (default proposer, one worker) inside
this process and prints when each milestone was reached, in seconds since the process started (from
``/proc/self/stat``): the CLI's imports, the env built (its first camera capture included), the
proposer / policy built, the first decision (``policy.act``), then every episode's wall time from its
record. Target: first decision ≤ 3 × a later episode's time.
Run: ``.venv/bin/python bench/bench_startup.py [--episodes 4] [--proposer NAME]``
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import tempfile
from pathlib import Path


def process_age() -> float:
    """Seconds since this process started (Linux: its start time in /proc/self/stat, in clock ticks since boot)."""
    ticks = os.sysconf("SC_CLK_TCK")
    start = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19]) / ticks
    uptime = float(Path("/proc/uptime").read_text().split()[0])
    return uptime - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--proposer", default=None, help="default: the default proposer")
    args = ap.parse_args()
    marks: list[tuple[str, float]] = [("python started, bench running", process_age())]
    import eval.cli

    marks.append(("eval.cli imported", process_age()))
    from eval import rollout
    from graspenvs.tasks.clutter_base import ClutterTableEnv

    init = ClutterTableEnv.__init__

    def timed_init(self, *a, **kw):
        init(self, *a, **kw)
        marks.append(("env built (first camera capture included)", process_age()))

    ClutterTableEnv.__init__ = timed_init
    components = rollout._components

    def timed_components(cfg):
        out = components(cfg)
        if not any(m[0].startswith("proposer") for m in marks):
            marks.append(("proposer, place proposer, policy built", process_age()))
            act = out[2].act

            def first_act(*a, **kw):
                if not any(m[0] == "first decision" for m in marks):
                    marks.append(("first decision", process_age()))
                return act(*a, **kw)

            out[2].act = first_act
        return out

    rollout._components = timed_components
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as tmp:
        argv = ["--task", "pick", "--policy", "oracle", "--episodes", str(args.episodes), "--workers", "1",
                "--out", tmp]
        if args.proposer:
            argv += ["--proposer", args.proposer]
        with open(os.devnull, "w") as quiet, contextlib.redirect_stdout(quiet):  # the results table
            eval.cli.main(argv)
        records = [json.loads(x) for x in (Path(tmp) / "episodes.jsonl").read_text().splitlines() if x.strip()]
    for name, t in marks:
        print(f"{t:7.2f} s  {name}")
    walls = [r["wall_time_s"] for r in sorted(records, key=lambda r: r["run"])]
    print("episode wall times: " + ", ".join(f"{w:.2f} s" for w in walls))
    first = dict(marks)["first decision"]
    if len(walls) > 1:
        later = statistics.median(walls[1:])
        print(f"first decision at {first:.2f} s = {first / later:.1f} × a later episode ({later:.2f} s, median of "
              f"{len(walls) - 1}); target ≤ 3 ×")


if __name__ == "__main__":
    main()
