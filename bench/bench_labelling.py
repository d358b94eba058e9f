"""Physics labels per second of the grasp-data generator (``grasp_models/diffusion/data_gen.py``).

Runs :func:`generate_scene` on ``--scenes`` fresh seen scenes in one process (each: a scene built and
settled, the fused cloud, 32 analytic + 24 perturbed + 16 random candidates, every candidate
executed from the restored settled state and labelled lifted / failure), and prints labels per
second and where the time goes. Before / after in one run:
``.venv/bin/python bench/compare_revisions.py --base REV bench/bench_labelling.py --scenes 4``.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch

import graspenvs  # noqa: F401
from grasp_models.antipodal import AntipodalProposer
from grasp_models.diffusion import data_gen


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenes", type=int, default=4)
    ap.add_argument("--seed", type=int, default=500000, help="first scene seed (held out of training data)")
    args = ap.parse_args()
    torch.set_num_threads(1)  # as each data_gen worker does
    env = gym.make("graspenvs/ClutterPick-v0", split="seen")
    proposer = AntipodalProposer(num_grasps=64)
    label_time = [0.0]
    inner = data_gen.label_grasps

    def timed(*a, **k):
        t0 = time.perf_counter()
        out = inner(*a, **k)
        label_time[0] += time.perf_counter() - t0
        return out

    data_gen.label_grasps = timed
    t0 = time.perf_counter()
    labels = positives = 0
    for i in range(args.scenes):
        d = data_gen.generate_scene(env, proposer, args.seed + i)
        labels += len(d["lifted"])
        positives += int((d["lifted"] >= 0).sum())
    total = time.perf_counter() - t0
    print(f"scenes: {args.scenes}  labels: {labels}  positive rate: {positives / max(labels, 1):.2f}")
    print(f"labels per second (whole generator): {labels / total:.2f}  ({total:.1f} s)")
    print(f"labels per second (labelling only) : {labels / label_time[0]:.2f}  ({label_time[0]:.1f} s; "
          f"the rest — scene build, settle, cloud, proposals — {total - label_time[0]:.1f} s)")
    print(f"per scene: {np.round(total / args.scenes, 2)} s")


if __name__ == "__main__":
    main()
