"""Place-primitive wall time against its physics floor (median ≤ 0.6 s; ≤ 5× the floor).

On the committed place cases (seen split), with the oracle's candidate: the place primitive alone
(IK planning, carry, contact-checked descent, open, retreat), the whole place step (primitive + park
+ settle + relation verdict + observation), and the primitive's physics floor — the same drive
targets replayed from the same start state, only ``px.step()`` timed (``physics_floor.py``).
Run: ``.venv/bin/python bench/bench_place_primitive.py [--cases 20]``; before / after in one run:
``.venv/bin/python bench/compare_revisions.py --base REV bench/bench_place_primitive.py``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
from physics_floor import ControlRecorder, replay_physics, summary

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
        start = base.get_state_dict()
        with ControlRecorder(base) as rec:
            t0 = time.perf_counter()
            execute_place(base, info["held_index"], parse_place_action(action))
            prim.append(time.perf_counter() - t0)
        steps.append(len(rec.targets))
        floor.append(replay_physics(base, start, rec.targets))
        env.reset(seed=0, options={"scene": case})  # the whole step, from the same start state
        t0 = time.perf_counter()
        _, _, _, _, info = env.step(action)
        step.append(time.perf_counter() - t0)
        ok += bool(info["success"])
    med = statistics.median
    print(f"places: {len(prim)}  oracle successes: {ok}")
    print(f"control steps per place primitive: median {med(steps):.0f} (20 Hz, 5 physics steps each)")
    print(summary("place primitive wall time", prim) + "  (target ≤ 0.6 s)")
    print(summary("whole place step         ", step) + "  (primitive + park + settle + verdict + observation)")
    print(summary("physics floor (px.step)  ", floor))
    ratio = [p / f for p, f in zip(prim, floor) if f > 0]  # f = 0: unreachable, nothing moved
    print(f"primitive / physics floor: median {med(ratio):.2f}x  (target ≤ 5x)")


if __name__ == "__main__":
    main()
