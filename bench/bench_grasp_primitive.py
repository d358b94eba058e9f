"""Grasp-primitive wall time vs. its physics-only floor (targets: median ≤ 0.3 s).

For each attempt the script records the primitive's wall time (IK planning, control, contact
checks) and the number of 20 Hz control steps it used, then replays the same number of control steps
with a constant joint target (ManiSkill controller + PhysX only) and of bare ``scene.step`` calls.
Run: ``.venv/bin/python bench/bench_grasp_primitive.py [--scenes 6]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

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
    prim, ctrl_floor, phys_floor, steps, reasons = [], [], [], [], []
    for seed in range(args.scenes):
        obs, _ = env.reset(seed=seed)
        v = obs["valid"] > 0
        grasps = proposer.propose(obs["points"][v], segmentation=obs["segmentation"][v])
        for i in range(min(3, len(grasps))):  # the top 3 proposals, each from the same start state
            env.reset(seed=seed)
            grasp = parse_grasp_action(grasps.action(i))
            n0 = base.control_steps
            t0 = time.perf_counter()
            out = execute_grasp(base, grasp)
            prim.append(time.perf_counter() - t0)
            n = base.control_steps - n0
            steps.append(n)
            reasons.append(out.failure_reason or "lifted")
            q = base.agent.robot.get_qpos()[0, :7].clone()
            t0 = time.perf_counter()
            for _ in range(n):
                base.control_step(q, 1.0)
            ctrl_floor.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            for _ in range(n * base._sim_steps_per_control):
                base.scene.step()
            phys_floor.append(time.perf_counter() - t0)
    med = statistics.median
    print(f"attempts: {len(prim)}  outcomes: { {r: reasons.count(r) for r in set(reasons)} }")
    print(f"control steps per primitive: median {med(steps):.0f} (20 Hz, 5 physics steps each)")
    print(f"grasp primitive wall time : median {med(prim):.3f} s  p90 {np.percentile(prim, 90):.3f} s  (target ≤ 0.3 s)")
    print(f"controller+physics floor  : median {med(ctrl_floor):.3f} s  (same control steps, constant target)")
    print(f"bare physics floor        : median {med(phys_floor):.3f} s  (scene.step only)")
    print(f"primitive / controller floor = {med(prim) / med(ctrl_floor):.2f}x")


if __name__ == "__main__":
    main()
