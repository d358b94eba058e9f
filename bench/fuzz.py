"""A longer fuzz run than ``tests/test_fuzz.py``: ``--iterations`` rounds of a malformed action, a valid
sampled action and a malformed scene dict on a ClutterPick env, with ``--seed``; prints how often each
defect was tried and fails (exit 1) on any undocumented exception or a malformed input that was accepted.
Run: ``.venv/bin/python bench/fuzz.py --iterations 300``
"""

from __future__ import annotations

import argparse
import collections
import sys
import time

import gymnasium as gym
import numpy as np

import graspenvs  # noqa: F401
from graspenvs.cases import load_cases
from graspenvs.fuzz import ACTION_ERRORS, SCENE_ERRORS, malformed_action, malformed_scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--iterations", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    env = gym.make("graspenvs/ClutterPick-v0", num_objects=6, camera_width=48, camera_height=48)
    env.action_space.seed(args.seed)
    cases = [c.to_dict() for c in load_cases("pick", "seen")]
    tried, problems = collections.Counter(), []
    t0 = time.perf_counter()
    env.reset(seed=args.seed)
    for it in range(args.iterations):
        kind, action = malformed_action(rng)
        tried[f"action:{kind}"] += 1
        try:
            env.step(action)
            problems.append(f"iteration {it}: malformed action {kind} accepted")
        except ACTION_ERRORS:
            pass
        except Exception as exc:  # noqa: BLE001 - the point is to catch what is not documented
            problems.append(f"iteration {it}: action {kind}: {type(exc).__name__}: {exc}")
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset(seed=args.seed + it)
        name, scene = malformed_scene(cases[it % len(cases)], rng)
        tried[f"scene:{name}"] += 1
        try:
            env.reset(seed=it, options={"scene": scene})
            problems.append(f"iteration {it}: malformed scene {name} accepted")
        except SCENE_ERRORS:
            pass
        except Exception as exc:  # noqa: BLE001
            problems.append(f"iteration {it}: scene {name}: {type(exc).__name__}: {exc}")
        env.reset(seed=it, options={"scene": cases[it % len(cases)]})
    print(f"{args.iterations} iterations in {time.perf_counter() - t0:.0f} s; tried:")
    for k, n in sorted(tried.items()):
        print(f"  {k:28s} {n}")
    print(f"undocumented outcomes: {len(problems)}")
    for p in problems[:20]:
        print("  " + p)
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
