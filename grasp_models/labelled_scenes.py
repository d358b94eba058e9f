"""Scene files of physics-labelled grasps, shared by the grasp-data generators (the diffusion model's,
:mod:`grasp_models.diffusion.data_gen`, and the evaluator's, :mod:`grasp_models.evaluator.data_gen`).

What they share: a scene prepared the same way (:func:`prepare_scene`: reset, 0 … ``max_removed``
objects taken out so clutter density varies as during an episode, settle; the env's own cameras give
the fused cloud), candidate grasps made the same way (:func:`perturb`, :func:`random_grasps`), one
``scene_XXXXXX.npz`` per scene written atomically and skipped on a re-run (:func:`write_scenes`), and a
``summary.json`` of totals (:func:`summarise`). The labels themselves come from
:func:`graspenvs.physics_labels.label_grasps`; the worker processes from
:func:`graspenvs.executor.map_workers`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from graspenvs.grasp_set import PANDA_MAX_WIDTH, GraspSet, frame_from_axes, matrix_to_quat_wxyz
from graspenvs.physics_labels import FAILURE_CODES, carry_label

STORED_POINTS = 8192  # points kept per scene (random subset of the valid fused cloud)


def perturb(grasps: GraspSet, rng: np.random.Generator, pos_sigma: float = 0.01,
            rot_sigma_deg: float = 15.0, width_delta: float = 0.01) -> GraspSet:
    """Noisy copies of ``grasps`` (world frame; position N(0, ``pos_sigma``) m, rotation about a random
    axis by N(0, ``rot_sigma_deg``), width ± ``width_delta`` m clipped to the hand)."""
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
    from graspenvs.gym_env import current_observation

    base = env.unwrapped
    obs = current_observation(env)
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


def scene_stats(d: dict[str, np.ndarray], seed: int) -> dict:
    """One scene file's row of the summary: grasps, positives, failure counts, generation time."""
    out = {"seed": int(seed), "grasps": len(d["lifted"]), "positives": int((d["lifted"] >= 0).sum()),
           "failures": np.bincount(d["failure"], minlength=len(FAILURE_CODES)).tolist(),
           "gen_time_s": float(d["gen_time_s"])}
    if "carried" in d:
        out["carry_positives"] = int(carry_label(d["lifted"], d["carried"], d["swing_deg"]).sum())
    return out


def write_scenes(out: str | Path, seeds: list[int], wid: int, make: Callable[[int], dict]) -> list[dict]:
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
        stats.append(scene_stats(d, s))
    return stats


def summarise(stats: list[dict], wall_s: float | None, **extra) -> dict:
    """Totals over per-scene stats (grasps, positives, failure counts, times) plus ``extra``."""
    n_g = sum(s["grasps"] for s in stats)
    n_p = sum(s["positives"] for s in stats)
    fails = np.sum([s["failures"] for s in stats], axis=0).tolist() if stats else [0] * len(FAILURE_CODES)
    carry = {"carry_positive_rate": sum(s["carry_positives"] for s in stats) / max(n_g, 1)} \
        if stats and all("carry_positives" in s for s in stats) else {}
    return {"scenes": len(stats), "grasps": n_g, "positives": n_p, "positive_rate": n_p / max(n_g, 1), **carry,
            "failure_counts": dict(zip(FAILURE_CODES, fails)),
            "wall_time_s": None if wall_s is None else round(wall_s, 1),
            "scene_time_s_sum": round(sum(s["gen_time_s"] for s in stats), 1), **extra}
