"""One episode, end to end: env observation → proposer → proposals → policy → env.step → record.

The record layout is documented in :mod:`eval.records`; all numbers come from the env's ``info``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from eval.observer import EpisodeObserver, observer_from_config
from eval.records import AttemptEntry, EpisodeRecord
from grasp_models.checkpoint_file import forget_loaded, loaded_files
from grasp_models.grasp_ops import attribute_to_objects
from graspenvs.executor import Job
from graspenvs.place_set import KIND_FREE, KIND_IN, KIND_NEAR
from graspenvs.proposals import propose_for_phase


@dataclass(frozen=True)
class EpisodeSpec:
    """What to run: a benchmark case (``scene``) or a fresh random scene from ``seed``."""

    key: str
    task: str
    split: str
    case_id: str
    run: int
    seed: int
    scene: dict | None = None  # ClutterScene.to_dict() for benchmark cases


def run_episode(env: gym.Env, proposer, policy, spec: EpisodeSpec, policy_name: str,
                proposer_name: str, place_proposer=None,
                observer: EpisodeObserver | None = None) -> EpisodeRecord:
    """Run one episode of any task and return its record (see :mod:`eval.records`).

    ``info["phase"]`` picks the proposer: ``proposer`` for grasps
    (given only the points inside ``info["grasp_region"]`` when the task states one) and
    ``place_proposer`` for places (also given ``held_index``). ``observer`` (optional) is told about
    the reset, every step and the end (recordings, videos).
    """
    t0 = time.perf_counter()
    options = {"scene": spec.scene} if spec.scene is not None else None  # the env validates the dict
    obs, info = env.reset(seed=spec.seed, options=options)
    policy.reset(seed=spec.seed)
    rng = np.random.default_rng(spec.seed)
    attempt_log: list[dict[str, Any]] = []
    termination = ""
    outside = 0  # proposals dropped for lying outside the action box, over the episode
    objects_initial = int(info["objects_initial"])
    if observer is not None:
        observer.on_reset(obs, info, spec)
    while True:
        t_prop = time.perf_counter()
        phase = info["phase"]
        counts: dict[str, int] = {}
        proposals = propose_for_phase(obs, info, proposer, place_proposer, rng, env.action_space, counts)
        if phase == "grasp":
            proposals = attribute_to_objects(obs, proposals)
        outside += counts["outside_action_space"]
        propose_s = time.perf_counter() - t_prop
        if len(proposals) == 0:
            termination = "no_candidate"
            break
        choice = policy.act(obs, proposals, info)
        obs_before = obs
        obs, _, terminated, truncated, info = env.step(proposals.action(choice))
        entry: AttemptEntry = {
            "phase": phase,
            "attempt": info["attempts"],
            "num_proposals": len(proposals),
            "outside_action_space": counts["outside_action_space"],
            "chosen": int(choice),
            "chosen_object": int(proposals.object_ids[choice]),
        }
        timing = env.get_wrapper_attr("last_timing")
        if phase == "grasp":
            entry.update(lifted_object=info["lifted_object"], lifted_is_target=info["lifted_is_target"],
                         failure_reason=info["failure_reason"], primitive_s=round(timing["attempt_time_s"], 4))
        else:
            entry.update(success=bool(info["success"]), failure_reason=info["place_failure_reason"],
                         primitive_s=round(timing["place_time_s"], 4), **place_choice(proposals, int(choice), info))
        entry["propose_s"] = round(propose_s, 4)
        attempt_log.append(entry)
        if observer is not None:
            observer.on_step(obs_before, proposals, int(choice), obs, info, attempt_log[-1])
        if terminated or truncated:
            termination = info["termination"]
            break
    record: EpisodeRecord = {
        "key": spec.key,
        "task": spec.task,
        "split": spec.split,
        "case_id": spec.case_id,
        "run": spec.run,
        "seed": spec.seed,
        "policy": policy_name,
        "proposer": proposer_name,
        "success": bool(info["success"]),
        "attempts": int(info["attempts"]),
        "grasp_attempts": int(info["grasp_attempts"]),
        "grasp_successes": sum(1 for a in attempt_log if a["phase"] == "grasp" and a["lifted_object"] >= 0),
        "objects_initial": objects_initial,
        "objects_removed": int(info["objects_removed"]),
        "termination": termination,
        "outside_action_space": outside,
        "wall_time_s": round(time.perf_counter() - t0, 3),
        "instruction": info["instruction"],
        "relation": info.get("relation"),
        "picked": info.get("picked"),
        "place_failure_reason": info.get("place_failure_reason"),
        "verdict": info.get("verdict"),
        "attempt_log": attempt_log,
        "checkpoints": loaded_files(),
    }
    if observer is not None:
        observer.on_end(record)
    return record


def place_choice(proposals, choice: int, info: dict[str, Any]) -> dict[str, Any]:
    """``chosen_kind`` and ``chosen_right`` of a place step: the chosen candidate's kind (in / near /
    free) and whether it fits the instruction — made for a valid reference with the kind of the
    relation's region (in-region: ``in``; out-region: ``near``, or a free table spot, which the
    oracle also takes when no ring spot is free). ``info`` is the step's (the task state is kept)."""
    kinds = getattr(proposals, "kinds", None)
    kind = str(kinds[choice]) if kinds is not None else ""
    on_ref = int(proposals.object_ids[choice]) in set(info.get("reference_indices", []))
    inside = info.get("relation_region") == "in"
    right = (on_ref and kind == KIND_IN) if inside else ((on_ref and kind == KIND_NEAR) or kind == KIND_FREE)
    return {"chosen_kind": kind, "chosen_right": bool(right)}


# ---------------------------------------------------------------- worker-process side
_CACHE: dict[str, Any] = {}


def _components(cfg: dict[str, Any]):
    """Env, proposer and policy for ``cfg``, built once per process and reused across episodes."""
    key = repr(sorted(cfg.items()))
    if _CACHE.get("key") != key:
        import graspenvs  # noqa: F401  (registers the env ids)
        from grasp_models.registry import make_place_proposer, make_proposer
        from graspenvs.threads import limit_blas_threads
        from policies import make_policy

        limit_blas_threads(1)  # one worker per core (graspenvs.threads)
        if "env" in _CACHE:
            _CACHE["env"].close()
        forget_loaded()  # the records list what this configuration's proposer and policy load
        env = gym.make(cfg["env_id"], **cfg["env_kwargs"])
        _CACHE.update(key=key, env=env, proposer=make_proposer(cfg["proposer"], cfg.get("proposer_set")),
                      place_proposer=make_place_proposer(), policy=make_policy(cfg["policy"], checkpoint=cfg.get("checkpoint")))
    return _CACHE["env"], _CACHE["proposer"], _CACHE["policy"], _CACHE["place_proposer"]


def run_job(job: Job) -> dict[str, Any]:
    """Executor entry point: ``job.payload`` = {"cfg": {...}, "spec": EpisodeSpec fields}.

    Optional ``cfg`` keys ``record_dir`` / ``video_dir`` (plain paths) ask for a rerun recording /
    video per episode (:func:`eval.observer.observer_from_config`).
    """
    cfg = job.payload["cfg"]
    env, proposer, policy, place_proposer = _components(cfg)
    return run_episode(env, proposer, policy, EpisodeSpec(**job.payload["spec"]), cfg["policy"], cfg["proposer"],
                       place_proposer=place_proposer, observer=observer_from_config(cfg, env))
