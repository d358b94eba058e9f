"""``graspenvs-eval``: rollout evaluation with the A² metrics, and the commands around it.

Examples::

    graspenvs-eval --task pick --split seen --policy oracle --runs 15 --out results/pick_seen   # = run ...
    graspenvs-eval --task place --split unseen --policy a2 --out results/place_unseen_a2
    graspenvs-eval --task pick --episodes 20 --seed 7 --policy random --out results/fresh  # fresh scenes
    graspenvs-eval table results/*                        # A² Table-4 layout from result dirs
    graspenvs-eval matrix --out results/table4 --runs 3   # every task × split × policy × proposer
    graspenvs-eval compare results/a results/b            # paired tests on the same scenes
    graspenvs-eval report results/pick_seen --out report/ # Markdown + PNG plots
    graspenvs-eval catalogue --split unseen               # the object catalogue
    graspenvs-eval proposers --show diffusion             # every knob of a proposer's preset
    graspenvs-eval --proposer diffusion --set refiner.pitch_tolerance=0.05 --out results/tol  # one knob changed
    graspenvs-eval make-cases --task place --out my_cases # settled benchmark cases into a new folder

Without a command, the arguments are those of ``run``. Results stream to ``OUT/episodes.jsonl`` (one
line per finished episode); ``OUT/summary.json`` is recomputed from those records at the end;
re-running with the same ``--out`` resumes. ``graspenvs-eval COMMAND --help`` explains each command.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from eval.config import BENCHMARK_SEED, DEFAULT_CAMERA_SIZE, EvalConfig
from eval.results import load_result_summary
from eval.run import run_eval
from grasp_models.presets import parse_assignments
from grasp_models.registry import DEFAULT_PROPOSER, proposer_names
from graspenvs.cases import ENV_IDS, SPLITS
from policies.registry import policy_names

__all__ = ["SUBCOMMANDS", "HelpFormatter", "Subcommand", "build_parser", "load_result_summary", "main", "run_eval",
           "with_command"]

DEFAULT_COMMAND = "run"


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions as written (examples keep their lines); every option's help ends with its default
    unless the help text already says it ("default: ..."), so ``--help`` states every default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if not action.option_strings or action.default is argparse.SUPPRESS or "default" in text.lower():
            return text
        value = action.default
        if isinstance(value, bool):
            shown = "on" if value else "off"
        elif value is None:
            shown = "none"
        elif isinstance(value, list | tuple):
            shown = " ".join(map(str, value))
        else:
            shown = str(value)
        return f"{text} (default: {shown.replace('%', '%%')})"


@dataclass(frozen=True)
class Subcommand:
    """One ``graspenvs-eval`` command: its one-line summary for the top-level ``--help``, and the
    ``"module:function"`` names of the function that adds its arguments to a parser and of the one that
    runs it with the parsed namespace (→ exit status). Imported only when the command is used."""

    name: str
    summary: str
    add_arguments: str
    run: str


def _load(target: str) -> Callable:
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


# Adding a command = one entry here (and its two functions in its own module).
SUBCOMMANDS: tuple[Subcommand, ...] = (
    Subcommand("run", "(default) run or resume one evaluation: episodes, OUT/episodes.jsonl, summary and table",
               "eval.cli:add_run_arguments", "eval.cli:run_command"),
    Subcommand("table", "print the A² Table-4 layout (task × policy / proposer, per split) from result dirs",
               "eval.cli:add_table_arguments", "eval.cli:table_command"),
    Subcommand("matrix", "run every task × split × policy × proposer cell, then write and print Table 4",
               "eval.matrix:add_matrix_arguments", "eval.matrix:matrix_command"),
    Subcommand("compare", "paired tests of two result dirs run on the same scenes (McNemar, Wilcoxon)",
               "eval.compare:add_compare_arguments", "eval.compare:compare_command"),
    Subcommand("report", "write a Markdown report with PNG plots from result dirs",
               "eval.report:add_report_arguments", "eval.report:report_command"),
    Subcommand("catalogue", "print an object catalogue (ids, labels, categories, colours, shapes, functions)",
               "eval.cli:add_catalogue_arguments", "eval.cli:catalogue_command"),
    Subcommand("proposers", "list the grasp proposers, or print every knob of one's preset (--show NAME)",
               "eval.proposers_cli:add_proposers_arguments", "eval.proposers_cli:proposers_command"),
    Subcommand("make-cases", "generate settled benchmark cases into a new folder (procedural or YCB objects)",
               "graspenvs.cases:add_make_cases_arguments", "graspenvs.cases:make_cases_command"),
)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``graspenvs-eval`` parser with one subparser per :data:`SUBCOMMANDS` entry; ``only`` = the
    one command whose arguments are added (its module imported), None = all of them."""
    p = argparse.ArgumentParser(prog="graspenvs-eval", description=__doc__, formatter_class=HelpFormatter)
    sub = p.add_subparsers(dest="command", title="commands", metavar="COMMAND",
                           description=f"without a command: {DEFAULT_COMMAND}")
    for cmd in SUBCOMMANDS:
        sp = sub.add_parser(cmd.name, help=cmd.summary, description=cmd.summary, formatter_class=HelpFormatter)
        if only is None or only == cmd.name:
            _load(cmd.add_arguments)(sp)
    return p


# ------------------------------------------------------------------------------------------- run
def add_run_arguments(p: argparse.ArgumentParser) -> None:
    p.description = __doc__
    p.add_argument("--task", choices=sorted(ENV_IDS), default="pick", help="pick, place or pick-n-place")
    p.add_argument("--split", choices=SPLITS, default="seen",
                   help="benchmark split: seen / unseen to report (unseen is a test set), val to choose and tune "
                        "(docs/protocol.md)")
    p.add_argument("--policy", default="oracle",
                   help=f"one of {', '.join(policy_names())}, or a plug-in 'package.module:factory' / entry point "
                        "of group graspenvs.policies; a2 = the A²-style learned alignment policy "
                        "(policies/checkpoints/alignment_v1.pt; place decisions: mixed with alignment_place_v2.pt); ppo = the same "
                        "network trained by PPO (needs --checkpoint RUN/policy.pt)")
    p.add_argument("--checkpoint", default=None,
                   help="a2 / ppo / plug-in policies only: another alignment-network checkpoint for both phases (e.g. a "
                        "PPO run's policy.pt), or the file a plug-in policy's factory gets as checkpoint= (default: the "
                        "shipped one; ppo needs one)")
    p.add_argument("--proposer", default=DEFAULT_PROPOSER,
                   help=f"grasp proposer: one of {', '.join(proposer_names())} "
                        "(grasp_models/registry.py), or a plug-in 'package.module:factory' / entry point of group "
                        "graspenvs.proposers; diffusion = diffusion samples → constraint filter → learned evaluator → "
                        "resampling of weak objects → genetic refinement; diffusion-raw = the diffusion model alone; "
                        "antipodal = the analytic sampler (~3x faster); antipodal+eval = its samples through the same "
                        "post-process; `graspenvs-eval proposers` lists them")
    p.add_argument("--set", dest="proposer_set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a knob of the proposer's preset (repeatable; KEY as `graspenvs-eval proposers "
                        "--show NAME` prints it, VALUE as JSON), e.g. --set refiner.pitch_tolerance=0.05; recorded "
                        "in meta.json (default: none, the preset as shipped)")
    p.add_argument("--runs", type=int, default=15, help="runs per benchmark case (A²: 15)")
    p.add_argument("--max-cases", type=int, default=None, help="evaluate only the first N cases (default: all)")
    p.add_argument("--episodes", type=int, default=None,
                   help="instead of the benchmark cases, run N fresh random scenes (default: the cases)")
    p.add_argument("--num-objects", type=int, default=None,
                   help="objects per fresh random scene (default: the benchmark's for the task and split: "
                        "pick 15 / unseen 10, place 8, pick-n-place 15 + 8 / unseen 10 + 8)")
    p.add_argument("--cases", dest="cases_dir", metavar="DIR", default=None,
                   help="read the benchmark cases from DIR/<task>_<split>.json, e.g. a make-cases --out folder "
                        "(default: the shipped cases)")
    p.add_argument("--object-set", choices=("procedural", "ycb"), default=None,
                   help="objects of fresh scenes; ycb needs ManiSkill's YCB assets (default: the cases' set, "
                        "procedural for fresh scenes)")
    p.add_argument("--seed", type=int, default=BENCHMARK_SEED, help="run r of a case uses seed SEED + r")
    p.add_argument("--camera-size", type=int, default=DEFAULT_CAMERA_SIZE, help="camera width = height (pixels)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (one simulator each)")
    p.add_argument("--executor", choices=["local", "ray"], default="local",
                   help="local: --workers processes on this machine; ray: Ray tasks (pip install \"graspenvs[ray]\")")
    p.add_argument("--address", default=None,
                   help="with --executor ray: a running cluster (auto, ray://HOST:10001) (default: a local Ray "
                        "with --workers CPUs)")
    p.add_argument("--out", required=True, help="results directory (resumed if it exists; required)")
    p.add_argument("--record", metavar="DIR", default=None,
                   help="write a rerun recording (.rrd) per episode to DIR; open it with `rerun FILE.rrd` "
                        "(default: none)")
    p.add_argument("--video", metavar="DIR", default=None,
                   help="write a video per episode to DIR (third-person camera, one frame per attempt) "
                        "(default: none)")
    p.add_argument("--video-size", type=int, default=320,
                   help="video frame width = height (pixels, a multiple of 16); rendering costs ~60 ms per "
                        "frame at 320 and ~100 ms at 512 on a CPU")


def run_command(a: argparse.Namespace) -> int:
    try:
        kwargs = {k: v for k, v in vars(a).items() if k not in ("command", "argv")}
        args = EvalConfig(**{**kwargs, "proposer_set": parse_assignments(kwargs["proposer_set"])})
    except ValueError as e:
        raise SystemExit(f"graspenvs-eval: --{e}") from None
    from graspenvs.executor import CtrlCWatch, JobError

    interrupted = f"\ninterrupted: finished episodes are in {args.out}/episodes.jsonl; re-run the same command to resume"
    try:
        with CtrlCWatch() as ctrl_c:
            run_eval(args)
    except KeyboardInterrupt:
        print(interrupted, file=sys.stderr)
        return 130
    except JobError as e:
        if ctrl_c.seen:  # Ctrl-C inside a simulator call, surfaced as the job's error
            print(interrupted, file=sys.stderr)
            return 130
        print(f"\ngraspenvs-eval: {e}\nfinished episodes are in {args.out}/episodes.jsonl; "
              "re-run the same command to resume (only the missing episodes run)", file=sys.stderr)
        return 1
    except (FileNotFoundError, ValueError) as e:  # bad input: results dir, case file, checkpoint
        print(f"graspenvs-eval: {e}", file=sys.stderr)
        return 2
    return 0


# ------------------------------------------------------------------------------------------- table
def add_table_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dirs", nargs="+", help="result directories written by graspenvs-eval --out")
    p.add_argument("--ci", action="store_true", help="add 95%% Wilson intervals to the success rates")
    p.add_argument("--allow-mixed", action="store_true",
                   help="print a table whose cells come from different code, marked as mixed (default: refuse)")


def table_command(a: argparse.Namespace) -> int:
    from eval.table import print_table4

    try:
        summaries = [load_result_summary(d) for d in a.dirs]
        print_table4(summaries, with_ci=a.ci, allow_mixed=a.allow_mixed)
    except (FileNotFoundError, ValueError) as e:
        print(f"graspenvs-eval table: {e}", file=sys.stderr)
        return 2
    return 0


# ------------------------------------------------------------------------------------------- catalogue
def add_catalogue_arguments(p: argparse.ArgumentParser) -> None:
    from graspenvs.objects.library import OBJECT_SETS

    p.add_argument("--object-set", choices=OBJECT_SETS, default="procedural",
                   help="procedural: the shipped objects; ycb: ManiSkill's YCB models (assets installed "
                        "locally); randomised: the grasp-model training shapes")
    p.add_argument("--split", choices=SPLITS, default=None, help="only this split (default: all objects)")


def catalogue_command(a: argparse.Namespace) -> int:
    from graspenvs.objects import catalogue_table, load_catalogue

    try:
        print(catalogue_table(load_catalogue(a.object_set), split=a.split))
    except FileNotFoundError as e:  # YCB assets not installed
        print(f"graspenvs-eval catalogue: {e}", file=sys.stderr)
        return 2
    return 0


# ------------------------------------------------------------------------------------------- main
def with_command(argv: Sequence[str]) -> list[str]:
    """``argv`` with :data:`DEFAULT_COMMAND` in front when it starts with an option other than ``--help``:
    ``graspenvs-eval --task pick ...`` is ``graspenvs-eval run --task pick ...``."""
    argv = list(argv)
    if argv and argv[0].startswith("-") and argv[0] not in ("-h", "--help"):
        return [DEFAULT_COMMAND, *argv]
    return argv


def main(argv: Sequence[str] | None = None) -> int:
    argv = with_command(sys.argv[1:] if argv is None else argv)
    if not argv:
        build_parser(only="").print_help()
        return 2
    names = {c.name for c in SUBCOMMANDS}
    a = build_parser(only=argv[0] if argv[0] in names else "").parse_args(argv)
    a.argv = argv[1:]  # the command's own arguments, as given (matrix writes them into table4.md)
    cmd = next(c for c in SUBCOMMANDS if c.name == a.command)
    return int(_load(cmd.run)(a))


if __name__ == "__main__":
    sys.exit(main())
