"""Behaviour-cloning data for the alignment policy: fresh seen-split scenes, proposals, oracle labels.

For each scene (env seed ``seed + i``; the benchmark cases are stored scenes and never generated
here) the env resets, the proposer of the task's phase proposes (the K best-scored are kept, as in
:class:`~graspenvs.proposal_wrapper.ProposalActionWrapper`), and ``STORED_POINTS`` cloud points on
objects are kept. Then ``instructions`` instructions are sampled for the **same** scene with the
task's own samplers (:func:`graspenvs.language.make_pick_instruction` over the objects on the table;
:func:`graspenvs.language.make_place_instruction` over the objects beside the held one), so one
scene reset yields several labelled decisions. Labels come from the privileged oracles in
:mod:`policies`: ``positives`` = the candidates the oracle would choose among (grasps on an
acceptable target; place candidates of the relation's kind on a valid reference), ``choice`` = the
oracle's pick (best-scored positive). Instructions with no positive candidate are dropped.

Pick scenes hold 6, 9, 12 or 15 objects (:data:`PICK_OBJECT_COUNTS`) so later, decluttered
decision states are covered too.

``--task pickplace`` labels both decisions of a pick-n-place episode with a **real grasp**: the first
grasp-phase state (pick instructions over the grasp zone's objects, points of the grasp zone; file
``pickplace-grasp_*.npz``), then the privileged oracle picks with ``--proposer``'s grasps until the
place phase and the place-phase state is labelled (place instructions over the place zone's
objects, points of the place zone, as the policy samples them; ``pickplace-place_*.npz``) — the
busier place zone, seen from the pick-n-place cameras, with the object in a real grasp.

One ``{task}_XXXXXXX.npz`` per scene (existing files are kept: a stopped run resumes), then
``summary_{task}.json``. The shipped checkpoint's data::

    python -m policies.alignment.data --task pick --scenes 700 --seed 700000 --out data/alignment
    python -m policies.alignment.data --task place --scenes 350 --seed 800000 --out data/alignment

(seeds 700000 / 800000 here are the pick / place envs' fresh piles of seen objects; the validation
cases with those seed bases are built from another catalogue, the seen objects plus the stand-ins.)
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from graspenvs.cases import ENV_IDS
from graspenvs.executor import map_workers

STORED_POINTS = 1024  # object points (above the table) kept per scene
NUM_PROPOSALS = 64
PICK_OBJECT_COUNTS = (6, 9, 12, 15)  # one env (~0.7 GB) per count and worker
TASK_ENV = {task: ENV_IDS[task] for task in ("pick", "place", "pickplace")}  # the tasks with BC data


def _labels(task: str, base, proposals, rng: np.random.Generator, count: int, phase: str = "grasp"):
    """Sample ``count`` instructions for the current scene; (texts, positives (n, K) bool, choices (n,)).

    Pick-n-place (``task="pickplace"``): ``phase`` "grasp" samples pick instructions over the grasp
    zone's objects, "place" place instructions over the place zone's (the held object excluded)."""
    from graspenvs.language import make_pick_instruction, make_place_instruction
    from graspenvs.tasks.placing import can_hold, can_support
    from policies.heuristic import OraclePolicy
    from policies.place import OraclePlacePolicy

    on_table = base.on_table()
    held = getattr(base, "held", None)  # the place tasks hold an object; ClutterPick has none
    if task == "pickplace":
        grasp_zone = phase == "grasp"
        on_table = [i for i in on_table if (i < base.n_grasp_zone) == grasp_zone and i != held]
        task = "pick" if grasp_zone else "place"
    specs = [base.specs[i] for i in on_table]
    fits = held is None or can_hold(base.specs[held])
    texts, positives, choices = [], [], []
    for _ in range(count if specs else 0):
        if task == "pick":
            ins = make_pick_instruction(rng, specs)
            fields = {"target_indices": [on_table[j] for j in ins.target_indices]}
            mask = OraclePolicy().preferred({}, proposals, fields)
        else:
            ins = make_place_instruction(rng, specs, "seen", in_region_ok=[fits and can_support(s) for s in specs])
            fields = {"relation_region": ins.region, "reference_indices": [on_table[j] for j in ins.reference_indices]}
            mask = OraclePlacePolicy().preferred({}, proposals, fields)
        if not mask.any():
            continue
        texts.append(ins.text)
        positives.append(mask)
        choices.append(int(np.argmax(np.where(mask, proposals.scores, -np.inf))))
    return texts, positives, choices


def _decision(env, task: str, name: str, seed: int, obs, info, rng, grasp_proposer, place_proposer,
              instructions: int, region=None) -> dict[str, np.ndarray] | None:
    """The labelled arrays of the env's current state (task name ``name`` in the file), or None."""
    from grasp_models.grasp_ops import attribute_to_objects
    from graspenvs.proposals import proposal_features, propose_for_phase, sample_scene_points, top_scored

    proposals = propose_for_phase(obs, info, grasp_proposer, place_proposer, rng, env.action_space)
    if info.get("phase", "grasp") == "grasp" and task == "pickplace":
        proposals = attribute_to_objects(obs, proposals)  # as the rollout does for grasps in a region
    proposals = top_scored(proposals, NUM_PROPOSALS)
    if len(proposals) == 0:
        return None
    texts, positives, choices = _labels(task, env.unwrapped, proposals, rng, instructions,
                                        phase=info.get("phase", "grasp"))
    if not texts:
        return None
    points, point_mask = sample_scene_points(obs, STORED_POINTS, rng, region=region)
    return {"task": np.array(name), "seed": np.array(seed), "proposals": proposal_features(proposals),
            "object_ids": proposals.object_ids, "points": points, "point_mask": point_mask,
            "texts": np.array(texts), "positives": np.stack(positives), "choices": np.array(choices)}


def generate_scene(env, task: str, seed: int, grasp_proposer, place_proposer,
                   instructions: int) -> dict[str, dict[str, np.ndarray]]:
    """One scene's arrays per file name prefix (see the module docstring); empty when nothing could
    be labelled."""
    from graspenvs.proposals import phase_region

    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    if task != "pickplace":
        d = _decision(env, task, task, seed, obs, info, rng, grasp_proposer, place_proposer, instructions)
        return {} if d is None else {task: d}
    out = {}
    d = _decision(env, task, "pickplace-grasp", seed, obs, info, rng, grasp_proposer, place_proposer,
                  instructions, region=phase_region(info))
    if d is not None:
        out["pickplace-grasp"] = d
    state = oracle_pick_until_place(env, obs, info, seed, rng, grasp_proposer, place_proposer)
    if state is None:
        return out
    obs, info = state
    d = _decision(env, task, "pickplace-place", seed, obs, info, rng, grasp_proposer, place_proposer,
                  instructions, region=phase_region(info))
    if d is not None:
        out["pickplace-place"] = d
    return out


def oracle_pick_until_place(env, obs, info, seed: int, rng: np.random.Generator, grasp_proposer, place_proposer):
    """Let the privileged oracle pick with ``grasp_proposer``'s real grasps (as a rollout does) until a
    pick-n-place env reaches its place phase: ``(obs, info)`` of that state, or None when the episode
    ends first (no target lifted)."""
    from grasp_models.grasp_ops import attribute_to_objects
    from graspenvs.proposals import propose_for_phase
    from policies import make_policy

    oracle = make_policy("oracle")
    oracle.reset(seed)
    while info["phase"] == "grasp":
        proposals = attribute_to_objects(obs, propose_for_phase(obs, info, grasp_proposer, place_proposer, rng,
                                                                env.action_space))
        if len(proposals) == 0:
            return None
        obs, _, terminated, truncated, info = env.step(proposals.action(oracle.act(obs, proposals, info)))
        if terminated or truncated:
            return None
    return obs, info


def _worker(job) -> list[dict]:
    wid, task, seeds, out, kw = job
    import gymnasium as gym

    import graspenvs  # noqa: F401
    from grasp_models.registry import make_place_proposer, make_proposer

    out = Path(out)
    rng = np.random.default_rng(seeds[0] if seeds else 0)
    envs: dict[int, object] = {}
    grasp, place = make_proposer(kw["proposer"]), make_place_proposer()
    stats = []
    for s in seeds:
        path = out / f"{task}_{s:07d}.npz"
        n_obj = int(rng.choice(PICK_OBJECT_COUNTS)) if task == "pick" else None
        if path.exists() or (out / f"{task}-done_{s:07d}").exists():
            continue
        if n_obj not in envs:  # object count is a constructor argument: one env per count
            envs[n_obj] = gym.make(TASK_ENV[task], split="seen",
                                   **({} if n_obj is None else {"num_objects": n_obj}))
        t0 = time.perf_counter()
        files = generate_scene(envs[n_obj], task, s, grasp, place, kw["instructions"])
        for name, d in files.items():
            np.savez_compressed(out / f"{name}_{s:07d}.npz", **d)
        if task == "pickplace":  # a pick-n-place scene may yield one file or none: mark it done
            (out / f"{task}-done_{s:07d}").touch()
        if not files:
            continue
        n = sum(len(d["texts"]) for d in files.values())
        stats.append({"seed": s, "decisions": n, "time_s": time.perf_counter() - t0})
        print(f"[w{wid}] {task} scene {s}: {n} decisions ({', '.join(files)}), {stats[-1]['time_s']:.1f} s", flush=True)
    for env in envs.values():
        env.close()
    return stats


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", choices=sorted(TASK_ENV), required=True)
    ap.add_argument("--out", default="data/alignment", help="output folder (git-ignored)")
    ap.add_argument("--scenes", type=int, default=700)
    ap.add_argument("--seed", type=int, default=700000, help="scene i uses env seed SEED + i")
    ap.add_argument("--workers", type=int, default=2, help="processes (one simulator each)")
    ap.add_argument("--instructions", type=int, default=12, help="instructions sampled per scene")
    ap.add_argument("--proposer", default="antipodal", help="grasp proposer (grasp_models.registry)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = [args.seed + i for i in range(args.scenes)]
    kw = {"instructions": args.instructions, "proposer": args.proposer}
    jobs = [(w, args.task, seeds[w:: args.workers], str(out), kw) for w in range(args.workers)]
    t0 = time.perf_counter()
    stats = map_workers(_worker, jobs)
    files = sorted(out.glob(f"{args.task}[_-]*.npz"))
    summary = {"task": args.task, "scenes_written_now": len(stats), "scene_files": len(files),
               "decisions_written_now": sum(s["decisions"] for s in stats),
               "wall_time_s": round(time.perf_counter() - t0, 1), **kw, "seed": args.seed}
    (out / f"summary_{args.task}.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
