"""One evaluation run: episodes of the benchmark cases (or fresh scenes) through the executor, records
streamed to ``OUT/episodes.jsonl`` (resumed), the summary written and printed.

:func:`run_eval` is what ``graspenvs-eval`` (:mod:`eval.cli`), the Table-4 matrix (:mod:`eval.matrix`)
and the RL script's held-out evaluation call with an :class:`~eval.config.EvalConfig`.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

import graspenvs
from eval.config import EvalConfig
from eval.metrics import summarise
from eval.provenance import check_resumable, merge_checkpoints, run_provenance
from eval.records import EpisodeLog, write_summary
from eval.rollout import EpisodeSpec, run_job
from eval.table import print_results
from graspenvs.cases import ENV_IDS, OBJECTS_PER_SCENE
from graspenvs.executor import Executor, Job, make_executor
from graspenvs.objects import load_catalogue

__all__ = ["run_eval"]


def _episode_specs(args: EvalConfig) -> tuple[list[EpisodeSpec], str]:
    """The episodes to run and their object set (the cases', checked against ``args.object_set``)."""
    from graspenvs.cases import load_cases

    if args.episodes is not None:
        specs = [EpisodeSpec(key=f"random/seed{args.seed}/ep{e:04d}", task=args.task, split=args.split,
                             case_id=f"random_{args.split}", run=e, seed=args.seed + e)
                 for e in range(args.episodes)]
        return specs, args.object_set or "procedural"
    cases = load_cases(args.task, args.split, args.cases_dir)
    object_sets = {c.object_set for c in cases}
    if len(object_sets) != 1 or (args.object_set is not None and object_sets != {args.object_set}):
        raise ValueError(f"the {args.task}/{args.split} cases use object set(s) {sorted(object_sets)}"
                         + (f", not {args.object_set!r} (--object-set)" if args.object_set else ""))
    if args.max_cases is not None:
        cases = cases[: args.max_cases]
    specs = [EpisodeSpec(key=f"{c.case_id}/run{r:02d}", task=args.task, split=args.split, case_id=c.case_id,
                         run=r, seed=args.seed + r, scene=c.to_dict())
             for c in cases for r in range(args.runs)]
    return specs, object_sets.pop()


def _cases_digest(task: str, split: str, folder: str | None = None) -> str:
    """SHA-256 of the case file, so a resume never mixes results from different cases."""
    from graspenvs.cases import case_file

    return hashlib.sha256(case_file(task, split, folder).read_bytes()).hexdigest()


def run_eval(args: EvalConfig, code: dict[str, Any] | None = None, executor: Executor | None = None) -> dict[str, Any]:
    """Run (or resume) one evaluation; stream records to ``args.out``, print and return the summary.

    ``meta.json`` records the configuration and the provenance (:mod:`eval.provenance`; ``code``: the
    state of the code to record, default the imported packages'). Resuming a directory made with other
    settings, code, libraries or checkpoints raises ``ValueError`` naming both and what to do.
    ``executor``: run the episodes there (e.g. a matrix's pool kept open across its cells); default one
    made from ``args.executor`` / ``workers`` / ``address``.
    """
    out = Path(args.out)
    log = EpisodeLog(out)
    env_kwargs = {"split": args.split, "camera_width": args.camera_size, "camera_height": args.camera_size}
    # objects per fresh scene: the flag, else the benchmark's size for this task / split (A²: unseen
    # scenes are smaller); benchmark cases bring their own objects.
    env_kwargs["num_objects"] = args.num_objects or OBJECTS_PER_SCENE[(args.task, args.split)]
    specs, object_set = _episode_specs(args)
    if object_set != "procedural":  # (absent for the procedural set: older results dirs resume unchanged)
        env_kwargs["object_set"] = object_set
    cfg = {"env_id": ENV_IDS[args.task], "env_kwargs": env_kwargs, "policy": args.policy,
           "proposer": args.proposer}
    if args.proposer_set:  # knob overrides of the proposer's preset (graspenvs-eval --set)
        cfg["proposer_set"] = dict(args.proposer_set)
    if args.checkpoint is not None:
        cfg["checkpoint"] = str(Path(args.checkpoint).resolve())
    provenance = run_provenance(code)
    meta = {"task": args.task, "split": args.split, "policy": args.policy, "proposer": args.proposer,
            **({"proposer_set": dict(args.proposer_set)} if args.proposer_set else {}), "runs": args.runs,
            "seed": args.seed, "episodes": args.episodes, "max_cases": args.max_cases, "env": cfg,
            "graspenvs_version": graspenvs.__version__, "catalogue_version": load_catalogue(object_set).version,
            "cases_sha256": _cases_digest(args.task, args.split, args.cases_dir) if args.episodes is None else None,
            "provenance": provenance}
    if args.cases_dir is not None:  # (absent for the shipped cases: older results dirs resume unchanged)
        meta["cases_dir"] = str(Path(args.cases_dir).resolve())
    # runs may grow on a resume: run r of a case has seed ``seed + r`` whatever the total, so a 3-run dir
    # resumed with --runs 15 adds runs 3..14 (and a 15-run dir read with --runs 3 summarises its first 3).
    meta = log.check_or_write_meta(meta, ignore=("provenance", "runs"))
    if args.episodes is None and args.runs > meta.get("runs", 0):
        meta["runs"] = args.runs
        log.write_meta(meta)
    done = log.done_keys()
    if done:
        check_resumable(meta.get("provenance"), provenance, out)
    elif meta.get("provenance") != _normalise_json(provenance):  # nothing recorded yet: nothing to mix
        meta["provenance"] = _normalise_json(provenance)
        log.write_meta(meta)
    stored = meta["provenance"]
    job_cfg = _with_observers(cfg, args)
    todo = [Job(s.key, {"cfg": job_cfg, "spec": s.__dict__}) for s in specs if s.key not in done]
    if done:
        print(f"resuming {out}: {len(done)} episodes already recorded, {len(todo)} to run", file=sys.stderr)
    if executor is None:
        executor = make_executor(args.executor, args.workers, args.address)
    t0 = time.perf_counter()
    with tqdm(total=len(specs), initial=len(specs) - len(todo), desc=f"{args.task}/{args.split}",
              unit="ep", file=sys.stderr, dynamic_ncols=True) as bar:
        for record in executor.map_unordered(run_job, todo):
            if merge_checkpoints(stored["checkpoints"], record.get("checkpoints", {}), out):
                log.write_meta(meta)
            log.append(record)
            bar.update(1)
            bar.set_postfix(success=f"{sum(r['success'] for r in log.load())}/{len(log)}")
    keys = {s.key for s in specs}
    records = [r for r in log.load() if r["key"] in keys]
    summary = summarise(records)
    summary.update(task=args.task, split=args.split, policy=args.policy, proposer=args.proposer,
                   run_wall_time_s=round(time.perf_counter() - t0, 2), provenance=stored)
    sets = "".join(f" --set {k}={json.dumps(v)}" for k, v in args.proposer_set.items())
    if args.proposer_set:
        summary["proposer_set"] = dict(args.proposer_set)
    write_summary(out, summary)
    print_results(summary, f"{args.task} / {args.split} — policy {args.policy}, proposer {args.proposer}{sets}")
    print(f"episodes: {out / 'episodes.jsonl'}   summary: {out / 'summary.json'}")
    return summary


def _normalise_json(obj: Any) -> Any:
    return json.loads(json.dumps(obj))


def _with_observers(cfg: dict[str, Any], args: EvalConfig) -> dict[str, Any]:
    """``cfg`` plus what ``--record`` / ``--video`` ask for (kept out of meta.json: they change no result)."""
    out = dict(cfg)
    if args.record:
        out["record_dir"] = str(Path(args.record).resolve())
        # the recording logs whole camera images: render the robot in full for them (the valid points,
        # all that the episode uses, are the same either way: graspenvs.sensor_visuals)
        out["env_kwargs"] = dict(out["env_kwargs"], sensor_robot="full")
    if args.video:
        out["video_dir"] = str(Path(args.video).resolve())
        size = {"width": args.video_size, "height": args.video_size}
        out["env_kwargs"] = dict(out["env_kwargs"], render_mode="rgb_array", human_render_camera_configs=size)
    return out
