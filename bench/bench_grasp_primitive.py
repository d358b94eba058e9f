"""Grasp-primitive wall time against its physics floor (target ≤ 5× the floor; moonshot ≤ 3×).

For the top 3 analytic proposals of ``--scenes`` fresh seen scenes, each from the same reset state:
the primitive's wall time (IK planning, drive targets, contact checks, physics), the number of
20 Hz control steps it ran, and its physics floor — the same drive targets replayed from the same
start state with nothing but ``px.step()`` timed (``physics_floor.py``).
Run: ``.venv/bin/python bench/bench_grasp_primitive.py [--scenes 6]``; before / after in one run:
``.venv/bin/python bench/compare_revisions.py --base REV bench/bench_grasp_primitive.py``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
from physics_floor import ControlRecorder, replay_physics, summary

import graspenvs  # noqa: F401
from grasp_models.registry import make_proposer
from graspenvs.grasp_primitive import execute_grasp, parse_grasp_action


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenes", type=int, default=6)
    args = ap.parse_args()
    env = gym.make("graspenvs/ClutterPick-v0")
    base = env.unwrapped
    proposer = make_proposer("antipodal")
    prim, floor, steps, reasons = [], [], [], []
    for seed in range(args.scenes):
        obs, _ = env.reset(seed=seed)
        v = obs["valid"] > 0
        grasps = proposer.propose(obs["points"][v], segmentation=obs["segmentation"][v])
        for i in range(min(3, len(grasps))):  # the top 3 proposals, each from the same start state
            env.reset(seed=seed)
            start = base.get_state_dict()
            grasp = parse_grasp_action(grasps.action(i))
            with ControlRecorder(base) as rec:
                t0 = time.perf_counter()
                out = execute_grasp(base, grasp)
                prim.append(time.perf_counter() - t0)
            reasons.append(out.failure_reason or "lifted")
            if not rec.targets:
                prim.pop()  # unreachable: planned, never moved; no physics to compare with
                continue
            steps.append(len(rec.targets))
            floor.append(replay_physics(base, start, rec.targets))
    ratio = [p / f for p, f in zip(prim, floor)]
    print(f"attempts: {len(reasons)}  outcomes: { {r: reasons.count(r) for r in sorted(set(reasons))} }")
    print(f"control steps per executed primitive: median {statistics.median(steps):.0f} "
          f"(20 Hz, {base._sim_steps_per_control} physics steps each)")
    print(summary("grasp primitive wall time ", prim))
    print(summary("physics floor (px.step)   ", floor))
    print(f"primitive / physics floor: median {statistics.median(ratio):.2f}x  (target ≤ 5x, moonshot ≤ 3x)")


if __name__ == "__main__":
    main()
