"""Wall time of whole pick episodes with the analytic proposer, cameras included (target median ≤ 2 s).

Also splits the time into proposer, primitives, and the rest (reset: scene rebuild + case load +
settle; observation rendering; settling after each attempt).
Run: ``.venv/bin/python bench/bench_pick_episode.py [--episodes 10] [--policy oracle]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym

import graspenvs  # noqa: F401
from eval.rollout import EpisodeSpec, run_episode
from grasp_models.registry import make_proposer
from graspenvs.cases import load_cases
from policies import make_policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--policy", default="oracle")
    args = ap.parse_args()
    env = gym.make("graspenvs/ClutterPick-v0")
    proposer, policy = make_proposer("antipodal"), make_policy(args.policy)
    cases = load_cases("pick", "seen")
    total, prop, prim, attempts = [], [], [], []
    for e in range(args.episodes):
        case = cases[e % len(cases)]
        spec = EpisodeSpec(key=f"bench/{e}", task="pick", split="seen", case_id=case.case_id, run=e,
                           seed=1234 + e, scene=case.to_dict())
        t0 = time.perf_counter()
        rec = run_episode(env, proposer, policy, spec, args.policy, "antipodal")
        total.append(time.perf_counter() - t0)
        prop.append(sum(a["propose_s"] for a in rec["attempt_log"]))
        prim.append(sum(a["primitive_s"] for a in rec["attempt_log"]))
        attempts.append(rec["attempts"])
    med = statistics.median
    print(f"episodes: {len(total)}  attempts per episode: median {med(attempts)}")
    print(f"pick episode wall time: median {med(total):.2f} s  max {max(total):.2f} s  (target ≤ 2 s)")
    print(f"  proposer, per episode: median {med(prop):.2f} s")
    print(f"  primitives (incl. settle, removal), per episode: median {med(prim):.2f} s")
    rest = [t - a - b for t, a, b in zip(total, prop, prim)]
    print(f"  rest (reset + case load, observations), per episode: median {med(rest):.2f} s")


if __name__ == "__main__":
    main()
