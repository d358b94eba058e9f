"""Policy decision time: one ``act`` call for K = 64 proposals (target ≤ 50 ms for the A²-style policy).

Times every policy on the same observations and proposals (pick scenes, a seen and an unseen place
scene): the
A²-style alignment policy with 1 and 2 torch threads (point sampling, features, instruction
encoding and the network: everything ``act`` does) with the instruction's text features cached
(every decision after the first of an instruction) and uncached (the MiniLM encoding and the
seen-sentence projection recomputed each call: a new instruction), and top_score / random / oracle
for reference.
Run: ``.venv/bin/python bench/bench_policy_inference.py [--repeats 50] [--scenes 3]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

import graspenvs  # noqa: F401
from grasp_models.language.grounding import SeenProjection, seen_projection
from grasp_models.language.text_embedding import _cached as embedding_cache
from grasp_models.registry import make_place_proposer, make_proposer
from graspenvs.proposals import propose_for_phase, top_scored
from policies import make_policy
from policies.alignment.policy import AlignmentPolicy
from policies.place import PhasePolicy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--scenes", type=int, default=3)
    ap.add_argument("--seed", type=int, default=4321)
    args = ap.parse_args()
    states = []
    # the unseen place scene: its reference is no seen label, so a2 also runs the shape grounding
    # (grasp_models/language/shape_grounding.py) on the full camera cloud
    for env_id, n, split in (("graspenvs/ClutterPick-v0", args.scenes, "seen"), ("graspenvs/ClutterPlace-v0", 1, "seen"),
                             ("graspenvs/ClutterPlace-v0", 1, "unseen")):
        env = gym.make(env_id, split=split)
        for s in range(n):
            obs, info = env.reset(seed=args.seed + s)
            props = top_scored(propose_for_phase(obs, info, make_proposer("antipodal"), make_place_proposer(),
                                                 np.random.default_rng(s), env.action_space), 64)
            states.append((env_id.split("/")[1].split("-")[0] + ("" if split == "seen" else " unseen"), obs, info, props))
        env.close()
    policies = {f"a2 ({t} thread{'s' if t > 1 else ''})": PhasePolicy(*[AlignmentPolicy(threads=t)] * 2) for t in (1, 2)}
    policies["a2 uncached (1)"] = policies["a2 (1 thread)"]
    policies.update({name: make_policy(name, seed=0) for name in ("top_score", "random", "oracle")})
    seen_projection()  # built once per process (timed separately below)
    t0 = time.perf_counter()
    SeenProjection()
    print(f"seen-sentence projection built in {time.perf_counter() - t0:.2f} s (once per process)")
    print(f"{'policy':<18} {'scene':<20} {'K':>3} {'median ms':>10} {'p90 ms':>8}")
    for name, policy in policies.items():
        uncached = name.startswith("a2 uncached")
        for env_name, obs, info, props in states:
            policy.reset(seed=0)
            policy.act(obs, props, info)  # warm-up
            times = []
            for _ in range(args.repeats):
                policy.reset(seed=0)
                if uncached:
                    embedding_cache.cache_clear()
                    SeenProjection.project.cache_clear()
                t0 = time.perf_counter()
                policy.act(obs, props, info)
                times.append(1e3 * (time.perf_counter() - t0))
            p90 = sorted(times)[int(0.9 * len(times)) - 1]
            print(f"{name:<18} {env_name:<20} {len(props):>3} {statistics.median(times):>10.2f} {p90:>8.2f}")


if __name__ == "__main__":
    main()
