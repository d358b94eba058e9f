"""``graspenvs-eval matrix``: the whole A² Table 4 — tasks × splits × policies × grasp proposers.

Every cell is one ordinary ``graspenvs-eval`` run into ``OUT/<task>_<split>_<policy>_<proposer>``
(raw ``episodes.jsonl`` kept, resumed when re-run, so a killed matrix loses nothing); place cells run
once per policy (no grasp proposer plays a part in a place episode; they are named ``..._place``).
At the end the Table-4 layout is printed and written to ``OUT/table4.md`` (with 95 % Wilson intervals).

Example (the table in docs/results.md)::

    graspenvs-eval matrix --out results/table4 --runs 3 --workers 2
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

from eval.config import EvalConfig
from eval.results import load_result_summary
from eval.run import run_eval
from eval.table import print_table4, table4_markdown
from grasp_models.registry import proposer_names
from policies.registry import policy_names

TASKS = ("pick", "place", "pickplace")
SPLITS = ("seen", "unseen")
MATRIX_POLICIES = ("a2", "oracle", "top_score", "random")
PROPOSERS = ("diffusion", "antipodal")  # default columns; any registry name may be asked for
PLACE_CELL_PROPOSER = "antipodal"


def _slug(name: str) -> str:
    """A plug-in's import path as a folder-name part ("my_pkg.mod:make" → "my_pkg.mod-make")."""
    return name.replace(":", "-").replace("/", "-")


def cells(tasks, splits, policies, proposers) -> list[tuple[str, str, str, str, str]]:
    """(task, split, policy, proposer, dir name) of every cell; place cells once per policy, always run
    with :data:`PLACE_CELL_PROPOSER` (unused in a place episode), so a later matrix with other
    ``proposers`` resumes them instead of being refused for changed settings."""
    out = []
    for task, split, policy in itertools.product(tasks, splits, policies):
        for proposer in ((PLACE_CELL_PROPOSER,) if task == "place" else proposers):
            name = f"{task}_{split}_{_slug(policy)}_{'place' if task == 'place' else _slug(proposer)}"
            out.append((task, split, policy, proposer, name))
    return out


def matrix_cli(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="graspenvs-eval matrix", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="folder of the cell result dirs and table4.md")
    ap.add_argument("--runs", type=int, default=15, help="runs per benchmark case (A²: 15)")
    ap.add_argument("--max-cases", type=int, default=None, help="only the first N cases of each split")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--executor", choices=["local", "ray"], default="local", help="as graspenvs-eval --executor")
    ap.add_argument("--address", default=None, help="as graspenvs-eval --address (Ray cluster)")
    ap.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS))
    ap.add_argument("--splits", nargs="+", choices=SPLITS, default=list(SPLITS))
    ap.add_argument("--policies", nargs="+", default=list(MATRIX_POLICIES),
                    help=f"default: the A² Table-4 rows; any of {', '.join(policy_names())} (ppo needs "
                         "--ppo-checkpoint) or plug-ins 'package.module:factory'")
    ap.add_argument("--ppo-checkpoint", default=None, metavar="FILE",
                    help="the policy.pt of a policies.rl.train run, for the ppo rows")
    ap.add_argument("--proposers", nargs="+", default=list(PROPOSERS),
                    help=f"any of {', '.join(proposer_names())} or plug-ins 'package.module:factory'")
    a = ap.parse_args(argv)
    if a.runs < 1 or a.workers < 1:
        raise SystemExit("--runs and --workers must be >= 1")
    out = Path(a.out)
    todo = cells(a.tasks, a.splits, a.policies, a.proposers)
    t0 = time.perf_counter()
    for k, (task, split, policy, proposer, name) in enumerate(todo, 1):
        print(f"[matrix {k}/{len(todo)}] {name}  ({time.perf_counter() - t0:.0f} s so far)", file=sys.stderr)
        try:
            run_eval(EvalConfig(out=str(out / name), task=task, split=split, policy=policy, proposer=proposer,
                                runs=a.runs, max_cases=a.max_cases, workers=a.workers,
                                executor=a.executor, address=a.address,
                                checkpoint=a.ppo_checkpoint if policy == "ppo" else None))
        except KeyboardInterrupt:
            print(f"\ninterrupted: finished cells and episodes are kept in {out}; re-run the same command "
                  "to resume", file=sys.stderr)
            return 130
    summaries = [load_result_summary(out / name) for *_, name in todo]
    (out / "table4.md").write_text(table4_markdown(summaries, with_ci=True))
    print_table4(summaries, with_ci=True)
    print(f"wrote {out / 'table4.md'} ({len(todo)} cells, {time.perf_counter() - t0:.0f} s)")
    return 0
