"""Diffusion proposer speed: proposals for one scene, K = 64, median wall time (target ≤ 150 ms).

Also times the antipodal proposer on the same observation for reference.
Run: ``.venv/bin/python bench/bench_diffusion_speed.py [--repeats 20] [--threads 1 2]``
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np

import graspenvs  # noqa: F401
from grasp_models.registry import make_proposer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--seed", type=int, default=123)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    env = gym.make("graspenvs/ClutterPick-v0")
    obs, _ = env.reset(seed=args.seed)
    v = obs["valid"] > 0
    pts, seg, rgb = obs["points"][v], obs["segmentation"][v], obs["rgb"][v]
    print(f"scene seed {args.seed}: {int(v.sum())} valid points, {len(env.unwrapped.objects)} objects")
    proposers = [(f"diffusion ({t} thread{'s' if t > 1 else ''})", make_proposer("diffusion", num_grasps=64, threads=t))
                 for t in args.threads]
    proposers.append(("antipodal", make_proposer("antipodal", num_grasps=64)))
    for name, prop in proposers:
        prop.propose(pts, segmentation=seg, rng=np.random.default_rng(0), colors=rgb)  # warm-up
        times, counts = [], []
        for r in range(args.repeats):
            t0 = time.perf_counter()
            g = prop.propose(pts, segmentation=seg, rng=np.random.default_rng(r), colors=rgb)
            times.append(time.perf_counter() - t0)
            counts.append(len(g))
        print(f"{name:24s}: median {1e3 * statistics.median(times):6.1f} ms  p90 {1e3 * np.percentile(times, 90):6.1f} ms"
              f"  grasps returned median {statistics.median(counts):.0f} (K = 64; target ≤ 150 ms)")
    env.close()


if __name__ == "__main__":
    main()
