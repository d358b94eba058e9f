"""Physics-labelled grasp data: seen-object clutter scenes, candidate grasps, lift-and-hold labels.

For each scene (seed ``seed + i``): a ClutterPick env (seen split; ``--object-set randomised`` for the
procedurally randomised training shapes) drops and settles a pile, a random
number of objects (0 … ``max_removed``) is taken out so clutter density varies as it does during an
episode, the env's own cameras give the fused cloud (rgb, segmentation, camera index per point), and
candidate grasps are drawn from

* the analytic :class:`~grasp_models.antipodal.AntipodalProposer` (its top ``num_antipodal``),
* perturbations of those (position N(0, 1 cm), rotation about a random axis by N(0, 15°), width ±1 cm),
* random grasps: a TCP near a random object point, a random approach in the upper hemisphere.

Each candidate is executed with the env's grasp primitive from the **same restored state**
(``BaseEnv.get_state_dict`` / ``set_state_dict`` + the robot parked and its controller reset: 0.3 ms,
against ~0.3 s for a scene rebuild). The labels are a deterministic function of the scene seed (each
scene is built afresh, then the same restore / execute sequence runs; ``tests/test_diffusion.py``).
A restore is not bit-identical to the first visit of the state — PhysX keeps contact caches — so a
grasp on the edge of holding may label differently at another position in the sequence. A
positive is an object lifted and held after the lift.

One ``scene_XXXXX.npz`` per scene (arrays documented in :func:`generate_scene`) and ``summary.json``.

Run::

    python -m grasp_models.diffusion.data_gen --out data/diffusion --scenes 300 --workers 2 --seed 0
    python -m grasp_models.diffusion.data_gen --out data/randomised --scenes 200 --seed 70000 --object-set randomised
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from pathlib import Path

import numpy as np

from graspenvs.grasp_set import PANDA_MAX_WIDTH, GraspSet, frame_from_axes, matrix_to_quat_wxyz

STORED_POINTS = 8192  # points kept per scene (random subset of the valid fused cloud)
FAILURE_CODES = {"": 0, "unreachable": 1, "collision": 2, "empty": 3, "slipped": 4}


def restore(base, state: dict) -> None:
    """Put the env back into a stored physics state with the arm parked and its controller reset."""
    from graspenvs.tasks.clutter_base import PARK_QPOS

    base.set_state_dict(state)
    base._set_robot(PARK_QPOS)


def label_grasps(base, state: dict, grasps: GraspSet) -> tuple[np.ndarray, np.ndarray]:
    """Execute each grasp from ``state``; returns (lifted scene index or -1, failure code) per grasp.

    ``base`` is the unwrapped :class:`~graspenvs.tasks.clutter_pick.ClutterPickEnv`; the env is left in
    ``state`` afterwards. Grasps outside the action box are labelled unreachable without execution.
    """
    from graspenvs.grasp_primitive import execute_grasp, parse_grasp_action

    lifted = np.full(len(grasps), -1, dtype=np.int64)
    code = np.zeros(len(grasps), dtype=np.int64)
    for i in range(len(grasps)):
        restore(base, state)
        try:
            action = parse_grasp_action(grasps.action(i))
        except ValueError:
            code[i] = FAILURE_CODES["unreachable"]
            continue
        out = execute_grasp(base, action)
        lifted[i] = out.lifted
        code[i] = FAILURE_CODES[out.failure_reason]
    restore(base, state)
    return lifted, code


def perturb(grasps: GraspSet, rng: np.random.Generator, pos_sigma: float = 0.01,
            rot_sigma_deg: float = 15.0, width_delta: float = 0.01) -> GraspSet:
    """Noisy copies of ``grasps`` (world frame; rotation about a random axis; width clipped to the hand)."""
    from scipy.spatial.transform import Rotation

    n = len(grasps)
    pos = grasps.positions + rng.normal(0.0, pos_sigma, (n, 3))
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.deg2rad(rng.normal(0.0, rot_sigma_deg, n))
    R = Rotation.from_rotvec(axis * angle[:, None]).as_matrix() @ grasps.rotations
    w = np.clip(grasps.widths + rng.uniform(-width_delta, width_delta, n), 0.01, PANDA_MAX_WIDTH)
    return GraspSet(pos, matrix_to_quat_wxyz(R), w, np.zeros(n), grasps.object_ids)


def random_grasps(points: np.ndarray, seg: np.ndarray, n: int, rng: np.random.Generator) -> GraspSet:
    """TCPs within 1 cm of random object points; approach from above (world z-component ≤ −0.2).

    (The 156 shipped training scenes were generated before this cap was exact: their random approaches
    reach z-components up to ≈ −0.197.)
    """
    obj = np.flatnonzero(seg >= 0)
    if len(obj) == 0 or n == 0:
        return GraspSet.empty()
    pick = rng.choice(obj, size=n)
    pos = points[pick] + rng.normal(0.0, 0.01, (n, 3))
    # Uniform on the spherical cap z ≤ −0.2 (a uniform z gives a uniform area density on a sphere).
    az = rng.uniform(-1.0, -0.2, n)
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    r = np.sqrt(1.0 - az ** 2)
    a = np.stack([r * np.cos(phi), r * np.sin(phi), az], axis=1)
    c = rng.normal(size=(n, 3))
    R = frame_from_axes(a, c)
    w = rng.uniform(0.02, PANDA_MAX_WIDTH, n)
    return GraspSet(pos, matrix_to_quat_wxyz(R), w, np.zeros(n), seg[pick])


def observe(env) -> dict[str, np.ndarray]:
    """The wrapper's numpy observation of the env as it is now, plus a camera index per point."""
    from graspenvs.gym_env import GraspEnvWrapper

    base, wrapper = env.unwrapped, env
    while not isinstance(wrapper, GraspEnvWrapper):
        wrapper = wrapper.env
    obs = wrapper._convert(base.get_obs())
    n_cam = base.camera_width * base.camera_height
    obs["camera"] = (np.arange(len(obs["points"])) // n_cam).astype(np.int8)
    return obs


def prepare_scene(env, seed: int, rng: np.random.Generator, max_removed: int = 7):
    """Reset to ``seed``, take 0 … ``max_removed`` objects out (``rng``; one always stays), settle.

    Returns ``((points, rgb, segmentation, camera), state)``: the valid points of the observation
    (world frame, metres) and the physics state to restore before each labelled grasp.
    """
    base = env.unwrapped
    env.reset(seed=seed)
    on_table = [i for i in range(len(base.objects)) if i not in base.removed]
    n_remove = int(rng.integers(0, max_removed + 1))
    for i in rng.permutation(on_table)[: min(n_remove, len(on_table) - 1)]:
        base.remove_object(int(i))
    base.settle()
    obs = observe(env)
    state = base.get_state_dict()
    v = obs["valid"] > 0
    return (obs["points"][v], obs["rgb"][v], obs["segmentation"][v], obs["camera"][v]), state


def generate_scene(env, proposer, seed: int, num_antipodal: int = 32, num_perturbed: int = 24,
                   num_random: int = 16, max_removed: int = 7) -> dict[str, np.ndarray]:
    """One labelled scene. Returned arrays (world frame, metres, quaternions wxyz):

    ``points`` (P, 3) f32, ``rgb`` (P, 3) u8, ``segmentation`` (P,) i16 (−1 table/background),
    ``camera`` (P,) i8 — P ≤ ``STORED_POINTS`` valid points; ``grasp_pos`` (G, 3), ``grasp_quat_wxyz``
    (G, 4), ``grasp_width`` (G,), ``grasp_source`` (G,) 0 antipodal / 1 perturbed / 2 random,
    ``lifted`` (G,) scene index lifted or −1, ``failure`` (G,) code (see ``FAILURE_CODES``),
    ``object_ids`` (O,) str — the catalogue id of each scene index (what ``segmentation`` and ``lifted``
    refer to; removed objects included), ``seed`` (the worker adds ``gen_time_s``).
    """
    base = env.unwrapped
    rng = np.random.default_rng(seed)
    (pts, rgb, seg, cam), state = prepare_scene(env, seed, rng, max_removed)
    anti = proposer.propose(pts, segmentation=seg, rng=rng, colors=rgb)[: num_antipodal]
    parts = [anti]
    src = [np.zeros(len(anti), np.int8)]
    if len(anti):
        pert = perturb(anti[rng.integers(0, len(anti), num_perturbed)], rng)
        parts.append(pert)
        src.append(np.ones(len(pert), np.int8))
    rnd = random_grasps(pts, seg, num_random, rng)
    parts.append(rnd)
    src.append(np.full(len(rnd), 2, np.int8))
    grasps = GraspSet.concat(parts)
    lifted, code = label_grasps(base, state, grasps)
    keep = rng.choice(len(pts), size=min(STORED_POINTS, len(pts)), replace=False)
    keep.sort()
    return {
        "points": pts[keep].astype(np.float32), "rgb": rgb[keep].astype(np.uint8),
        "segmentation": seg[keep].astype(np.int16), "camera": cam[keep].astype(np.int8),
        "grasp_pos": grasps.positions.astype(np.float32), "grasp_quat_wxyz": grasps.quats_wxyz.astype(np.float32),
        "grasp_width": grasps.widths.astype(np.float32), "grasp_source": np.concatenate(src),
        "lifted": lifted, "failure": code, "object_ids": np.array([spec.id for spec in base.specs]),
        "seed": np.int64(seed),
    }


def _file_stats(d, seed: int) -> dict:
    return {"seed": int(seed), "grasps": len(d["lifted"]), "positives": int((d["lifted"] >= 0).sum()),
            "failures": np.bincount(d["failure"], minlength=len(FAILURE_CODES)).tolist(),
            "gen_time_s": float(d["gen_time_s"])}


def write_scenes(out: str | Path, seeds: list[int], wid: int, make) -> list[dict]:
    """``make(seed)`` → scene dict for each seed without a ``scene_XXXXXX.npz`` in ``out`` yet (resume),
    saved atomically (a killed run leaves no half-written file); returns per-scene stats."""
    stats = []
    for s in seeds:
        path = Path(out) / f"scene_{s:06d}.npz"
        if path.exists():
            d = dict(np.load(path))
        else:
            t0 = time.perf_counter()
            d = make(s)
            d["gen_time_s"] = np.float64(time.perf_counter() - t0)
            tmp = path.with_suffix(".tmp.npz")
            np.savez_compressed(tmp, **d)
            tmp.replace(path)
            print(f"[w{wid}] scene {s}: {len(d['lifted'])} grasps, {(d['lifted'] >= 0).mean():.2f} positive, "
                  f"{d['gen_time_s']:.1f} s", flush=True)
        stats.append(_file_stats(d, s))
    return stats


def map_workers(worker, jobs: list, processes: int | None = None) -> list:
    """``worker`` (a top-level function of one job tuple → list of per-scene rows) over ``jobs``, flattened:
    in this process for one job, else ``processes`` (default: one per job) worker processes through
    :class:`eval.executor.LocalProcessExecutor`
    (the evaluation's executor: a failing job raises ``JobError`` naming its worker, Ctrl-C cancels the
    rest; scene files already written stay, and a re-run skips them)."""
    if len(jobs) == 1:
        return list(worker(jobs[0]))
    from eval.executor import Job, LocalProcessExecutor

    todo = [Job(f"job {i} (worker {j[0]})", {"args": j}) for i, j in enumerate(jobs)]
    parts = LocalProcessExecutor(processes or len(jobs)).map_unordered(functools.partial(_run_worker, worker), todo)
    return [s for part in parts for s in part["stats"]]


def _run_worker(worker, job) -> dict:
    return {"stats": list(worker(job.payload["args"]))}


def summarise(stats: list[dict], wall_s: float | None, **extra) -> dict:
    """Totals over per-scene stats (grasps, positives, failure counts, times) plus ``extra``."""
    n_g = sum(s["grasps"] for s in stats)
    n_p = sum(s["positives"] for s in stats)
    fails = np.sum([s["failures"] for s in stats], axis=0).tolist() if stats else [0] * len(FAILURE_CODES)
    return {"scenes": len(stats), "grasps": n_g, "positives": n_p, "positive_rate": n_p / max(n_g, 1),
            "failure_counts": dict(zip(FAILURE_CODES, fails)),
            "wall_time_s": None if wall_s is None else round(wall_s, 1),
            "scene_time_s_sum": round(sum(s["gen_time_s"] for s in stats), 1), **extra}


def _worker(args: tuple[int, list[int], str, dict]) -> list[dict]:
    wid, seeds, out, kw = args
    import torch

    torch.set_num_threads(1)
    import gymnasium as gym

    import graspenvs  # noqa: F401
    from grasp_models.antipodal import AntipodalProposer

    env = gym.make("graspenvs/ClutterPick-v0", split="seen", num_objects=kw["num_objects"],
                   object_set=kw["object_set"])
    proposer = AntipodalProposer(num_grasps=64)
    stats = write_scenes(out, seeds, wid, lambda s: generate_scene(
        env, proposer, s, kw["num_antipodal"], kw["num_perturbed"], kw["num_random"]))
    env.close()
    return stats


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="data/diffusion", help="output folder (git-ignored)")
    ap.add_argument("--scenes", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0, help="scene i uses env seed SEED + i")
    ap.add_argument("--workers", type=int, default=2, help="processes (one simulator each)")
    ap.add_argument("--num-objects", type=int, default=15)
    ap.add_argument("--object-set", default="procedural",
                    help="objects of the piles: 'procedural' (the catalogue's seen split) or 'randomised' (200 "
                         "procedurally randomised training shapes, graspenvs.objects.randomised)")
    ap.add_argument("--num-antipodal", type=int, default=32)
    ap.add_argument("--num-perturbed", type=int, default=24)
    ap.add_argument("--num-random", type=int, default=16)
    ap.add_argument("--summarise", action="store_true",
                    help="only write summary.json for the scene files already in --out (e.g. after a stopped run)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    seeds = [args.seed + i for i in range(args.scenes)]
    kw = {"num_objects": args.num_objects, "object_set": args.object_set, "num_antipodal": args.num_antipodal,
          "num_perturbed": args.num_perturbed, "num_random": args.num_random}
    chunks = [(w, seeds[w:: args.workers], str(out), kw) for w in range(args.workers)]
    t0 = time.perf_counter()
    if args.summarise:
        stats = [_file_stats(np.load(f), int(np.load(f)["seed"])) for f in sorted(out.glob("scene_*.npz"))]
    else:
        stats = map_workers(_worker, chunks)
    summary = summarise(stats, None if args.summarise else time.perf_counter() - t0, workers=args.workers,
                        seed=args.seed, split="seen", **kw)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
