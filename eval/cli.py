"""``graspenvs-eval``: rollout evaluation with the A² metrics.

Examples::

    graspenvs-eval --task pick --split seen --policy oracle --proposer antipodal --runs 15 --out results/pick_seen
    graspenvs-eval --task place --split unseen --policy random --out results/place_unseen_random
    graspenvs-eval --task pickplace --split seen --policy oracle --out results/pickplace_seen
    graspenvs-eval --task pick --episodes 20 --seed 7 --policy random --out results/random_scenes
    graspenvs-eval table results/*                   # A² Table-4 layout from result dirs
    graspenvs-eval matrix --out results/table4 --runs 3   # every task × split × policy × proposer
    graspenvs-eval catalogue --split unseen          # print the object catalogue
    graspenvs-eval make-cases --task place            # regenerate the committed benchmark cases
    graspenvs-eval --task pick --max-cases 1 --runs 2 --record rec/ --video vid/ --out results/look
    graspenvs-eval report results/pick_seen results/look --out report/   # Markdown + PNG plots

Results stream to ``OUT/episodes.jsonl`` (one line per finished episode); ``OUT/summary.json`` is
recomputed from those records at the end. Re-running with the same ``--out`` resumes.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

import graspenvs
from eval.config import BENCHMARK_SEED, DEFAULT_CAMERA_SIZE, EvalConfig
from eval.executor import Job, make_executor
from eval.metrics import summarise
from eval.records import EpisodeLog, write_summary
from eval.rollout import EpisodeSpec, run_job
from eval.table import print_results
from grasp_models.registry import proposer_names
from graspenvs.cases import ENV_IDS, OBJECTS_PER_SCENE
from graspenvs.objects import load_catalogue
from policies.registry import policy_names


def _episode_specs(args: EvalConfig) -> list[EpisodeSpec]:
    from graspenvs.cases import load_cases

    if args.episodes is not None:
        return [EpisodeSpec(key=f"random/seed{args.seed}/ep{e:04d}", task=args.task, split=args.split,
                            case_id=f"random_{args.split}", run=e, seed=args.seed + e)
                for e in range(args.episodes)]
    cases = load_cases(args.task, args.split)
    if args.max_cases is not None:
        cases = cases[: args.max_cases]
    return [EpisodeSpec(key=f"{c.case_id}/run{r:02d}", task=args.task, split=args.split, case_id=c.case_id,
                        run=r, seed=args.seed + r, scene=c.to_dict())
            for c in cases for r in range(args.runs)]


def _cases_digest(task: str, split: str) -> str:
    """Content hash of the case file, so a resume never mixes results from different cases."""
    from graspenvs.cases import case_file

    return hashlib.sha256(case_file(task, split).read_bytes()).hexdigest()[:16]


def run_eval(args: EvalConfig) -> dict[str, Any]:
    """Run (or resume) one evaluation; stream records to ``args.out``, print and return the summary."""
    out = Path(args.out)
    log = EpisodeLog(out)
    env_kwargs = {"split": args.split, "camera_width": args.camera_size, "camera_height": args.camera_size}
    # objects per fresh scene: the flag, else the benchmark's size for this task / split (A²: unseen
    # scenes are smaller); benchmark cases bring their own objects.
    env_kwargs["num_objects"] = args.num_objects or OBJECTS_PER_SCENE[(args.task, args.split)]
    cfg = {"env_id": ENV_IDS[args.task], "env_kwargs": env_kwargs, "policy": args.policy,
           "proposer": args.proposer}
    if args.checkpoint is not None:
        cfg["checkpoint"] = str(Path(args.checkpoint).resolve())
    specs = _episode_specs(args)
    log.check_or_write_meta({"task": args.task, "split": args.split, "policy": args.policy,
                             "proposer": args.proposer, "runs": args.runs, "seed": args.seed,
                             "episodes": args.episodes, "max_cases": args.max_cases, "env": cfg,
                             "graspenvs_version": graspenvs.__version__,
                             "catalogue_version": load_catalogue().version,
                             "cases_sha256": _cases_digest(args.task, args.split) if args.episodes is None else None})
    done = log.done_keys()
    job_cfg = _with_observers(cfg, args)
    todo = [Job(s.key, {"cfg": job_cfg, "spec": s.__dict__}) for s in specs if s.key not in done]
    if done:
        print(f"resuming {out}: {len(done)} episodes already recorded, {len(todo)} to run", file=sys.stderr)
    executor = make_executor(args.executor, args.workers, args.address)
    t0 = time.perf_counter()
    with tqdm(total=len(specs), initial=len(specs) - len(todo), desc=f"{args.task}/{args.split}",
              unit="ep", file=sys.stderr, dynamic_ncols=True) as bar:
        for record in executor.map_unordered(run_job, todo):
            log.append(record)
            bar.update(1)
            bar.set_postfix(success=f"{sum(r['success'] for r in log.load())}/{len(log)}")
    keys = {s.key for s in specs}
    records = [r for r in log.load() if r["key"] in keys]
    summary = summarise(records)
    summary.update(task=args.task, split=args.split, policy=args.policy, proposer=args.proposer,
                   run_wall_time_s=round(time.perf_counter() - t0, 2))
    write_summary(out, summary)
    print_results(summary, f"{args.task} / {args.split} — policy {args.policy}, proposer {args.proposer}")
    print(f"episodes: {out / 'episodes.jsonl'}   summary: {out / 'summary.json'}")
    return summary


def load_result_summary(path: str | Path) -> dict[str, Any]:
    """A result dir's summary, recomputed from its episode records (the summary file may be stale or absent)."""
    out = Path(path)
    if not (out / "episodes.jsonl").exists():
        raise FileNotFoundError(f"{out} is not a result dir (no episodes.jsonl); run graspenvs-eval --out {out} first")
    log = EpisodeLog(out)
    records = log.load()
    if not records:
        raise ValueError(f"{out} has no finished episodes yet")
    summary = summarise(records)
    summary.update({k: records[0].get(k) for k in ("task", "split", "policy", "proposer")})
    return summary


def table_cli(argv: list[str]) -> int:
    from eval.table import print_table4

    ap = argparse.ArgumentParser(prog="graspenvs-eval table",
                                 description="Print the A² Table-4 layout (task × policy/proposer, seen / unseen) "
                                             "from result directories.")
    ap.add_argument("dirs", nargs="+", help="result directories written by graspenvs-eval --out")
    ap.add_argument("--ci", action="store_true", help="add 95%% Wilson intervals to the success rates")
    a = ap.parse_args(argv)
    try:
        summaries = [load_result_summary(d) for d in a.dirs]
        print_table4(summaries, with_ci=a.ci)
    except (FileNotFoundError, ValueError) as e:
        print(f"graspenvs-eval table: {e}", file=sys.stderr)
        return 2
    return 0


def _with_observers(cfg: dict[str, Any], args: EvalConfig) -> dict[str, Any]:
    """``cfg`` plus what ``--record`` / ``--video`` ask for (kept out of meta.json: they change no result)."""
    out = dict(cfg)
    if args.record:
        out["record_dir"] = str(Path(args.record).resolve())
    if args.video:
        out["video_dir"] = str(Path(args.video).resolve())
        size = {"width": args.video_size, "height": args.video_size}
        out["env_kwargs"] = dict(cfg["env_kwargs"], render_mode="rgb_array", human_render_camera_configs=size)
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="graspenvs-eval", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", choices=sorted(ENV_IDS), default="pick")
    p.add_argument("--split", choices=["seen", "unseen"], default="seen")
    p.add_argument("--policy", default="oracle",
                   help=f"one of {', '.join(policy_names())}, or a plug-in 'package.module:factory' / entry point "
                        "of group graspenvs.policies; a2 = the A²-style learned alignment policy "
                        "(policies/checkpoints/alignment_v1.pt); ppo = the same network trained by PPO (needs "
                        "--checkpoint RUN/policy.pt)")
    p.add_argument("--checkpoint", default=None,
                   help="a2 / ppo / plug-in policies only: another alignment-network checkpoint (e.g. a PPO run's "
                        "policy.pt), or the file a plug-in policy's factory gets as checkpoint=")
    p.add_argument("--proposer", default="antipodal",
                   help=f"grasp proposer: one of {', '.join(proposer_names())} (grasp_models/registry.py), or a "
                        "plug-in 'package.module:factory' / entry point of group graspenvs.proposers; diffusion = diffusion samples → constraint filter → "
                        "genetic refinement → learned evaluator; diffusion-raw = the diffusion model alone; "
                        "antipodal+eval = antipodal samples through the same post-process")
    p.add_argument("--runs", type=int, default=15, help="runs per benchmark case (A²: 15)")
    p.add_argument("--max-cases", type=int, default=None, help="evaluate only the first N cases")
    p.add_argument("--episodes", type=int, default=None,
                   help="instead of the benchmark cases, run N fresh random scenes")
    p.add_argument("--num-objects", type=int, default=None,
                   help="objects per fresh random scene (default: the benchmark's for the task and split: "
                        "pick 15 / unseen 10, place 8, pick-n-place 15 + 8 / unseen 10 + 8)")
    p.add_argument("--seed", type=int, default=BENCHMARK_SEED)
    p.add_argument("--camera-size", type=int, default=DEFAULT_CAMERA_SIZE, help="camera width = height (pixels)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (one simulator each)")
    p.add_argument("--executor", choices=["local", "ray"], default="local",
                   help="local: --workers processes on this machine; ray: Ray tasks (pip install \"graspenvs[ray]\")")
    p.add_argument("--address", default=None,
                   help="with --executor ray: a running cluster (auto, ray://HOST:10001); default: a local Ray "
                        "with --workers CPUs")
    p.add_argument("--out", required=True, help="results directory (resumed if it exists)")
    p.add_argument("--record", metavar="DIR", default=None,
                   help="write a rerun recording (.rrd) per episode to DIR; open it with `rerun FILE.rrd`")
    p.add_argument("--video", metavar="DIR", default=None,
                   help="write a video per episode to DIR (third-person camera, one frame per attempt)")
    p.add_argument("--video-size", type=int, default=320,
                   help="video frame width = height (pixels, a multiple of 16); rendering costs ~60 ms per "
                        "frame at 320 and ~100 ms at 512 on a CPU")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "catalogue":
        from graspenvs.objects import catalogue_table, load_catalogue

        ap = argparse.ArgumentParser(prog="graspenvs-eval catalogue")
        ap.add_argument("--object-set", default="procedural")
        ap.add_argument("--split", choices=["seen", "unseen"], default=None)
        a = ap.parse_args(argv[1:])
        print(catalogue_table(load_catalogue(a.object_set), split=a.split))
        return 0
    if argv and argv[0] == "table":
        return table_cli(argv[1:])
    if argv and argv[0] == "matrix":
        from eval.matrix import matrix_cli

        return matrix_cli(argv[1:])
    if argv and argv[0] == "report":
        from eval.report import report_cli

        return report_cli(argv[1:])
    if argv and argv[0] == "make-cases":
        from graspenvs.cases import make_cases_cli

        return make_cases_cli(argv[1:])
    try:
        args = EvalConfig(**vars(_parser().parse_args(argv)))
    except ValueError as e:
        raise SystemExit(f"graspenvs-eval: --{e}") from None
    from eval.executor import JobError

    try:
        run_eval(args)
    except KeyboardInterrupt:
        print(f"\ninterrupted: finished episodes are in {args.out}/episodes.jsonl; "
              "re-run the same command to resume", file=sys.stderr)
        return 130
    except JobError as e:
        print(f"\ngraspenvs-eval: {e}\nfinished episodes are in {args.out}/episodes.jsonl; "
              "re-run the same command to resume (only the missing episodes run)", file=sys.stderr)
        return 1
    except (FileNotFoundError, ValueError) as e:  # bad input: results dir, case file, checkpoint
        print(f"graspenvs-eval: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
