"""Place-primitive wall time vs. its controller+physics floor (target: median ≤ 0.6 s).

On the committed place cases (seen split), with the oracle's candidate: the place primitive alone
(IK planning, carry, contact-checked descent, open, retreat), the whole place step (primitive + park
+ settle + relation verdict), and the same number of 20 Hz control steps replayed with a constant
joint target (ManiSkill controller + PhysX only).
Run: ``.venv/bin/python bench/bench_place_primitive.py [--cases 20]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

import graspenvs  # noqa: F401
from grasp_models.registry import make_place_proposer
from graspenvs.cases import load_cases
from graspenvs.place_primitive import execute_place, parse_place_action
from policies import make_policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cases", type=int, default=20)
    args = ap.parse_args()
    env = gym.make("graspenvs/ClutterPlace-v0")
    base = env.unwrapped
    proposer, policy = make_place_proposer(), make_policy("oracle")
    prim, step, floor, steps, ok = [], [], [], [], 0
    for case in load_cases("place", "seen")[: args.cases]:
        obs, info = env.reset(seed=0, options={"scene": case})
        v = obs["valid"] > 0
        cands = proposer.propose(obs["points"][v], segmentation=obs["segmentation"][v],
                                 rng=np.random.default_rng(0), held_index=info["held_index"])
        policy.reset(seed=0)
        action = cands.action(policy.act(obs, cands, info))
        n0 = base.control_steps
        t0 = time.perf_counter()
        execute_place(base, info["held_index"], parse_place_action(action))
        prim.append(time.perf_counter() - t0)
        n = base.control_steps - n0
        steps.append(n)
        env.reset(seed=0, options={"scene": case})  # the whole step, from the same start state
        t0 = time.perf_counter()
        _, _, _, _, info = env.step(action)
        step.append(time.perf_counter() - t0)
        ok += bool(info["success"])
        q = base.agent.robot.get_qpos()[0, :7].clone()
        t0 = time.perf_counter()
        for _ in range(n):
            base.control_step(q, 1.0)
        floor.append(time.perf_counter() - t0)
    med = statistics.median
    print(f"places: {len(prim)}  oracle successes: {ok}")
    print(f"control steps per place primitive: median {med(steps):.0f} (20 Hz, 5 physics steps each)")
    print(f"place primitive wall time : median {med(prim):.3f} s  p90 {np.percentile(prim, 90):.3f} s  (target ≤ 0.6 s)")
    print(f"whole place step          : median {med(step):.3f} s  p90 {np.percentile(step, 90):.3f} s  "
          "(primitive + park + settle + verdict + observation)")
    print(f"controller+physics floor  : median {med(floor):.3f} s  (same control steps, constant target)")
    print(f"primitive / controller floor = {med(prim) / med(floor):.2f}x")


if __name__ == "__main__":
    main()
