"""``graspenvs-eval matrix``: the whole A² Table 4 — tasks × splits × policies × grasp proposers.

Every cell is one ordinary ``graspenvs-eval`` run into ``OUT/<task>_<split>_<policy>_<proposer>``
(raw ``episodes.jsonl`` kept, resumed when re-run, so a killed matrix loses nothing); place cells run
once per policy (no grasp proposer plays a part in a place episode; they are named ``..._place``).
At the end the Table-4 layout is printed and written to ``OUT/table4.md`` (with 95 % Wilson intervals)
under a header that says what produced it: the commit and code hash (one state of the code, taken at
the start, is recorded for every cell; a table whose cells come from different code is refused), the
date, the command, runs per case, the machine and the wall time. Nothing in it is edited by hand:
docs/results.md's Table 4 is that file, pasted by ``python scripts/paste_table4.py OUT/table4.md``.

Example (the table in docs/results.md)::

    graspenvs-eval matrix --out results/table4 --runs 15 --workers 2
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import itertools
import shlex
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from eval.config import EvalConfig
from eval.provenance import code_provenance, describe_code, machine_info
from eval.results import load_result_summary
from eval.run import run_eval
from eval.table import print_table4, provenance_lines, table4_markdown
from grasp_models.registry import proposer_names
from graspenvs.cases import CASE_COUNTS, REPORT_SPLITS, SPLITS
from graspenvs.executor import make_executor
from policies.registry import policy_names

TASKS = ("pick", "place", "pickplace")
MATRIX_POLICIES = ("a2", "oracle", "top_score", "random")
PROPOSERS = ("diffusion", "antipodal")  # default columns; any registry name may be asked for
PLACE_CELL_PROPOSER = "antipodal"


def _slug(name: str) -> str:
    """A plug-in's import path as a folder-name part ("my_pkg.mod:make" → "my_pkg.mod-make")."""
    return name.replace(":", "-").replace("/", "-")


def _cell_complete(cell: Path, task: str, split: str, runs: int, max_cases: int | None) -> bool:
    """Whether a cell's results dir already holds every episode of ``runs`` runs per case (a cell
    with fewer runs is resumed and grows: not complete)."""
    from graspenvs.cases import load_cases

    if not (cell / "summary.json").exists():
        return False
    cases = len(load_cases(task, split)[:max_cases])
    return int(load_result_summary(cell).get("episodes", 0)) >= cases * runs


def cells(tasks, splits, policies, proposers) -> list[tuple[str, str, str, str, str]]:
    """(task, split, policy, proposer, dir name) of every cell; place cells once per policy, always run
    with :data:`PLACE_CELL_PROPOSER` (unused in a place episode), so a later matrix with other
    ``proposers`` resumes them instead of being refused for changed settings. A task / split pair
    without cases (pick has no val-novel cases) has no cells."""
    out = []
    for task, split, policy in itertools.product(tasks, splits, policies):
        if (task, split) not in CASE_COUNTS:
            continue
        for proposer in ((PLACE_CELL_PROPOSER,) if task == "place" else proposers):
            name = f"{task}_{split}_{_slug(policy)}_{'place' if task == 'place' else _slug(proposer)}"
            out.append((task, split, policy, proposer, name))
    return out


def add_matrix_arguments(ap: argparse.ArgumentParser) -> None:
    ap.description = __doc__
    ap.add_argument("--out", required=True, help="folder of the cell result dirs and table4.md (required)")
    ap.add_argument("--runs", type=int, default=15, help="runs per benchmark case (A²: 15)")
    ap.add_argument("--max-cases", type=int, default=None, help="only the first N cases of each split (default: all)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (one simulator each)")
    ap.add_argument("--executor", choices=["local", "ray"], default="local", help="as graspenvs-eval --executor")
    ap.add_argument("--address", default=None, help="as graspenvs-eval --address (Ray cluster)")
    ap.add_argument("--tasks", nargs="+", choices=TASKS, default=list(TASKS), help="the table's task rows")
    ap.add_argument("--splits", nargs="+", choices=SPLITS, default=list(REPORT_SPLITS),
                    help="the table's split columns; Table 4 reports seen and unseen, val is the split to tune on")
    ap.add_argument("--policies", nargs="+", default=list(MATRIX_POLICIES),
                    help=f"any of {', '.join(policy_names())} (ppo needs --ppo-checkpoint) or plug-ins "
                         "'package.module:factory' (default: the A² Table-4 rows, a2 oracle top_score random)")
    ap.add_argument("--ppo-checkpoint", default=None, metavar="FILE",
                    help="the policy.pt of an eval.train_rl run, for the ppo rows")
    ap.add_argument("--proposers", nargs="+", default=list(PROPOSERS),
                    help=f"any of {', '.join(proposer_names())} or plug-ins 'package.module:factory'")


def matrix_command(a: argparse.Namespace) -> int:
    if a.runs < 1 or a.workers < 1:
        raise SystemExit("--runs and --workers must be >= 1")
    out = Path(a.out)
    todo = cells(a.tasks, a.splits, a.policies, a.proposers)
    code = code_provenance()  # one state of the code for every cell, even if the checkout moves on
    complete_before = sum(1 for task, split, *_, name in todo
                          if _cell_complete(out / name, task, split, a.runs, a.max_cases))
    t0 = time.perf_counter()
    summaries = []  # each over this invocation's episodes only (a cell holding more runs is cut to --runs)
    executor = make_executor(a.executor, a.workers, a.address)
    # one pool of local worker processes for every cell: each worker imports, sets up its renderer and
    # loads the checkpoints once, not once per cell (it rebuilds only the env when the task or split
    # changes); in-process and Ray executors have no pool to keep
    keep = executor.kept_open() if hasattr(executor, "kept_open") else contextlib.nullcontext()
    with keep:
        for k, (task, split, policy, proposer, name) in enumerate(todo, 1):
            print(f"[matrix {k}/{len(todo)}] {name}  ({time.perf_counter() - t0:.0f} s so far)", file=sys.stderr)
            try:
                summary = run_eval(EvalConfig(out=str(out / name), task=task, split=split, policy=policy,
                                              proposer=proposer, runs=a.runs, max_cases=a.max_cases,
                                              workers=a.workers, executor=a.executor, address=a.address,
                                              checkpoint=a.ppo_checkpoint if policy == "ppo" else None),
                                   code=code, executor=executor)
                summaries.append({**summary, "result_dir": str(out / name)})
            except KeyboardInterrupt:
                print(f"\ninterrupted: finished cells and episodes are kept in {out}; re-run the same command "
                      "to resume", file=sys.stderr)
                return 130
    try:
        provenance_lines(summaries)
    except ValueError as e:
        print(f"graspenvs-eval matrix: {e}", file=sys.stderr)
        return 2
    header = table4_header(summaries, a.argv, a.runs, time.perf_counter() - t0, complete_before, len(todo))
    (out / "table4.md").write_text(header + "\n" + table4_markdown(summaries, with_ci=True))
    print_table4(summaries, with_ci=True)
    print(f"wrote {out / 'table4.md'} ({len(todo)} cells, {time.perf_counter() - t0:.0f} s)")
    return 0


def table4_header(summaries: list[Mapping[str, Any]], argv: list[str], runs: int, wall_s: float,
                  complete_before: int, n_cells: int) -> str:
    """The lines above the table in ``table4.md``: what produced it (module doc)."""
    code = (summaries[0].get("provenance") or {}).get("code")
    episodes = sum(int(s.get("episodes", 0)) for s in summaries)
    episode_s = sum(float(s.get("wall_time_s") or 0.0) for s in summaries)
    m = machine_info()
    resumed = f"; {complete_before} of {n_cells} cells were complete before this invocation" if complete_before else ""
    lines = [
        f"- code: {describe_code(code)}",
        f"- written: {dt.datetime.now(dt.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
        f"- command: `graspenvs-eval matrix {shlex.join(argv)}`",
        f"- {runs} runs per case, {len(summaries)} cells, {episodes} episodes",
        f"- machine: {m['cpus']} CPUs, {m['platform']}, Python {m['python']}",
        (f"- wall time: {wall_s / 60:.1f} min for this invocation{resumed}; episodes' own wall time "
        f"{episode_s / 60:.1f} min in all"),
        ("- cells: success rate (mean over cases, A²'s split score) [95 % Wilson interval] / planning steps "
        "(mean grasp attempts over successful episodes); place: success only"),
    ]
    return "\n".join(lines) + "\n"
