"""Write every proposer's proposals on a few fixed scenes to one ``.npz``, or compare two such files.

With ``bench/compare_revisions.py`` this checks that a change meant to be a pure speed-up leaves the
proposals bit-identical (positions, quaternions, widths, scores, object ids; ``np.array_equal``)::

    .venv/bin/python bench/compare_revisions.py --base REV bench/dump_proposals.py --out results/proposals
    .venv/bin/python bench/dump_proposals.py --compare results/proposals/base.npz results/proposals/working-tree.npz

The file name is ``$GRASPENVS_BENCH_LABEL.npz`` (``base`` / ``working-tree``; ``proposals.npz`` alone).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from graspenvs.cases import SPLITS

FIELDS = ("positions", "quats_wxyz", "widths", "scores", "object_ids")


def dump(out: Path, proposers: list[str], seeds: list[int], splits: list[str]) -> None:
    import gymnasium as gym
    import torch

    import graspenvs  # noqa: F401
    from grasp_models.registry import make_proposer
    from graspenvs.cases import ENV_IDS, OBJECTS_PER_SCENE

    torch.set_num_threads(1)
    props = {n: make_proposer(n, num_grasps=64) for n in proposers}
    arrays: dict[str, np.ndarray] = {}
    for split in splits:
        env = gym.make(ENV_IDS["pick"], split=split, num_objects=OBJECTS_PER_SCENE["pick", split])
        for seed in seeds:
            obs, _ = env.reset(seed=seed)
            v = obs["valid"] > 0
            for name, prop in props.items():
                g = prop.propose(obs["points"][v], segmentation=obs["segmentation"][v],
                                 rng=np.random.default_rng(seed), colors=obs["rgb"][v])
                for f in FIELDS:
                    arrays[f"{split}/{seed}/{name}/{f}"] = getattr(g, f)
        env.close()
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{os.environ.get('GRASPENVS_BENCH_LABEL', 'proposals')}.npz"
    np.savez(path, **arrays)
    print(f"{len(arrays)} arrays ({len(proposers)} proposers × {len(splits) * len(seeds)} scenes) → {path}")


def compare(a_path: str, b_path: str) -> int:
    with np.load(a_path) as a, np.load(b_path) as b:
        keys = sorted(set(a.files) | set(b.files))
        differ = [k for k in keys if k not in a.files or k not in b.files
                  or a[k].shape != b[k].shape or not np.array_equal(a[k], b[k])]
    print(f"{len(keys)} arrays compared, {len(differ)} differ" + (f": {differ[:10]}" if differ else " (bit-identical)"))
    return 1 if differ else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="results/proposals", help="folder for the .npz")
    ap.add_argument("--proposers", nargs="+", default=["diffusion", "diffusion-raw", "antipodal+eval", "antipodal"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[11, 12, 13], help="scene seeds per split")
    ap.add_argument("--splits", nargs="+", default=["val"], choices=SPLITS,
                    help="object splits of the fresh scenes (val: the tuning split; seen / unseen are test sets)")
    ap.add_argument("--compare", nargs=2, metavar=("A.npz", "B.npz"), help="compare two dumps instead")
    args = ap.parse_args()
    if args.compare:
        sys.exit(compare(*args.compare))
    dump(Path(args.out), args.proposers, args.seeds, args.splits)


if __name__ == "__main__":
    main()
