"""Train LieGrasPFormer on the physics-labelled scenes of :mod:`grasp_models.diffusion.data_gen`.

Ground truth = the **positive** grasps of a scene (lifted and held; seen objects only). Each grasp's
*grasp point* is the object model point nearest to its TCP (within 3 cm). Per sample, with M
predicted grasp points x_i:

* **Gaussian quality target** (paper): q_i = exp(−d_i² / 2σ²), d_i the distance from x_i to the nearest
  ground-truth grasp point (k-NN, k = 1), σ = ``sigma`` (1 cm); binary cross-entropy on the quality logit.
* **Lie-algebra transformation loss** (paper): for x_i within ``match_radius`` (1.5 cm) of a ground-truth
  grasp point, ‖log(T_gt⁻¹ T_pred)‖² with the exact SE(3) logarithm (:mod:`.lie`; translation part in
  units of 3 cm), T_gt = (R_gt, p_gt − x_i) the ground truth shifted by the point offset. Choice where
  the paper is vague: the loss takes the **minimum over the ground-truth grasps within the radius**
  (and over the jaw's 180° twin R_gt·diag(−1, −1, 1)), not the nearest one alone — several grasps
  start near one point (a mug from the rim or the handle), and regressing their mean would give a
  grasp that is none of them.
* **Opening**: L1 (in cm) between the predicted and the chosen ground truth's width, same points.

AdamW, learning rate decayed by a cosine over the budget. Augmentation: a new random point sample per step and a random rotation of the whole scene about the
vertical through the objects' centroid (grasps rotated with it). The last ``--val-scenes`` scenes
(by seed) are held out for the validation losses in the log.

Run (``scripts/train_liegrasp.sh`` regenerates data and both shipped checkpoints)::

    python -m grasp_models.liegrasp.train --data data/diffusion --minutes 15 --out grasp_models/checkpoints/liegrasp_v1.pt
    python -m grasp_models.liegrasp.train --data data/diffusion --minutes 15 --no-transformer \\
        --out grasp_models/checkpoints/liegrasp_pointnet_v1.pt
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from grasp_models.diffusion.dataset import load_scenes
from grasp_models.diffusion.points import COORD_SCALE, OFFSET_SCALE, sample_model_points
from grasp_models.liegrasp.checkpoint import save_liegrasp
from grasp_models.liegrasp.lie import se3_log
from grasp_models.liegrasp.model import LieGrasPFormer, twist_pose
from graspenvs.grasp_set import JAW_FLIP, quat_wxyz_to_matrix

MAX_ANCHOR_DIST = 0.03  # m: a ground-truth grasp farther than this from every object point is dropped
MAX_GT = 64             # ground-truth grasps per sample (padded)


def gaussian_quality(d: torch.Tensor, sigma: float) -> torch.Tensor:
    """The Gaussian quality target of a grasp point at distance ``d`` (m) from the nearest ground truth."""
    return torch.exp(-(d * d) / (2 * sigma * sigma))


def make_batch(scenes: list[dict[str, np.ndarray]], rng: np.random.Generator, config: dict[str, Any],
               augment: bool = True) -> dict[str, torch.Tensor]:
    """Model inputs and padded ground truth (scene frame, metres) for one sample of each scene."""
    xs, anchors, tcps, rots, widths, masks = [], [], [], [], [], []
    for s in scenes:
        mp = None
        while mp is None:
            mp = sample_model_points(s["points"], s["rgb"], rng, config["num_object_points"], config["num_table_points"])
        pos = s["grasp_pos"].astype(np.float64) - mp.centre
        rot = quat_wxyz_to_matrix(s["grasp_quat_wxyz"].astype(np.float64))
        keep = s["lifted"] >= 0
        pos, rot, width = pos[keep], rot[keep], s["grasp_width"][keep].astype(np.float64)
        xyz = mp.xyz - mp.centre
        if augment:
            Rz = Rotation.from_euler("z", rng.uniform(0, 2 * np.pi)).as_matrix()
            xyz, pos, rot = xyz @ Rz.T, pos @ Rz.T, Rz @ rot
        obj = xyz[: config["num_object_points"]]
        d, j = cKDTree(obj).query(pos) if len(pos) else (np.zeros(0), np.zeros(0, int))
        ok = d <= MAX_ANCHOR_DIST
        if ok.sum() > MAX_GT:
            ok[np.flatnonzero(ok)[rng.permutation(ok.sum())[MAX_GT:]]] = False
        g = int(ok.sum())
        pad = MAX_GT - g
        anchors.append(np.concatenate([obj[j[ok]], np.zeros((pad, 3))]))
        tcps.append(np.concatenate([pos[ok], np.zeros((pad, 3))]))
        rots.append(np.concatenate([rot[ok], np.tile(np.eye(3), (pad, 1, 1))]))
        widths.append(np.concatenate([width[ok], np.zeros(pad)]))
        masks.append(np.arange(MAX_GT) < g)
        x = mp.features()
        x[:, :3] = xyz / COORD_SCALE
        xs.append(x)
    f = lambda a, dt=torch.float32: torch.from_numpy(np.stack(a)).to(dt)
    return {"x": f(xs), "anchor": f(anchors), "tcp": f(tcps), "rot": f(rots), "width": f(widths),
            "mask": f(masks, torch.bool)}


def losses(model: LieGrasPFormer, batch: dict[str, torch.Tensor], sigma: float = 0.01,
           match_radius: float = 0.015) -> dict[str, torch.Tensor]:
    """The three losses of the module docstring (means over the batch) and their weighted ``total``."""
    out = model(batch["x"])
    p = out["points"] * COORD_SCALE                                       # (B, M, 3) m, scene frame
    d = torch.cdist(p, batch["anchor"])                                   # (B, M, G)
    d = torch.where(batch["mask"][:, None], d, torch.full_like(d, 1e3))
    q_target = gaussian_quality(d.min(-1).values, sigma)
    quality = torch.nn.functional.binary_cross_entropy_with_logits(out["quality_logit"], q_target)
    R_p, t_p = twist_pose(out)                                           # (B, M, …)
    near = d < match_radius                                               # (B, M, G)
    matched = near.any(-1)
    if not matched.any():
        pose = width = out["twist"].sum() * 0.0
    else:
        # the (grasp point, ground truth) pairs within the radius: T_gt = (R_gt, p_gt − x), the ground truth
        # shifted by the point offset; a point's error is its minimum over those pairs and the jaw twins
        b, m, g = torch.nonzero(near, as_tuple=True)
        t_gt = batch["tcp"][b, g] - p[b, m]
        errs = []
        for R_gt in (batch["rot"][b, g], batch["rot"][b, g] @ torch.tensor(JAW_FLIP, dtype=torch.float32)):
            Rt = R_gt.transpose(-1, -2)
            xi = se3_log(Rt @ R_p[b, m], (Rt @ (t_p[b, m] - t_gt)[..., None])[..., 0])
            errs.append((xi[..., :3] / OFFSET_SCALE).pow(2).sum(-1) + xi[..., 3:].pow(2).sum(-1))
        err = torch.full(near.shape, float("inf")).index_put((b, m, g), torch.minimum(*errs))
        best, g = err.min(-1)                                             # (B, M)
        pose = best[matched].mean()
        width_gt = torch.gather(batch["width"], 1, g)                     # (B, M)
        width = (out["width"] - width_gt)[matched].abs().mean() / 0.01
    total = quality + pose + 0.5 * width
    return {"total": total, "quality": quality, "pose": pose, "width": width, "matched": matched.float().mean()}


def train(data: str | Path | list[dict[str, np.ndarray]], out: str | Path, minutes: float | None = 15.0, steps: int | None = None,
          batch_size: int = 8, lr: float = 1e-3, val_scenes: int = 10, seed: int = 0, threads: int = 2,
          config: dict[str, Any] | None = None, log_path: str | Path | None = None, scene_limit: int | None = None,
          progress: bool = True, log_every: int = 25) -> dict[str, Any]:
    """Train until ``steps`` or ``minutes`` (whichever comes first; one of them must be given), save the
    checkpoint to ``out``, append one JSON line of losses per 25 steps (and the first) to ``log_path``;
    returns the meta (with ``history``: those rows). ``data`` is a folder of scene files or the scenes."""
    if minutes is None and steps is None:
        raise ValueError("give minutes or steps")
    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    rng = np.random.default_rng(seed)
    scenes = load_scenes(data, scene_limit) if isinstance(data, (str, Path)) else list(data)
    scenes = [s for s in scenes if (s["lifted"] >= 0).any()]
    if len(scenes) <= val_scenes:
        raise ValueError(f"{len(scenes)} scenes with positives: need more than --val-scenes {val_scenes}")
    train_s, val_s = scenes[: len(scenes) - val_scenes], scenes[len(scenes) - val_scenes:]
    model = LieGrasPFormer(config)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    val_batch = make_batch(val_s, np.random.default_rng(12345), model.config, augment=False) if val_s else None
    log = open(log_path, "a") if log_path else None  # noqa: SIM115 (closed below)
    t0 = time.perf_counter()
    budget = None if minutes is None else 60.0 * minutes
    step, history = 0, []
    bar = tqdm(total=steps, desc="liegrasp", unit="step", disable=not progress)
    try:
        while (steps is None or step < steps) and (budget is None or time.perf_counter() - t0 < budget):
            model.train()
            # cosine decay over the budget (time or steps, whichever is tighter)
            frac = max(0.0 if budget is None else (time.perf_counter() - t0) / budget,
                       0.0 if steps is None else step / steps)
            for group in opt.param_groups:
                group["lr"] = lr * 0.5 * (1.0 + np.cos(np.pi * min(frac, 1.0)))
            idx = rng.choice(len(train_s), size=min(batch_size, len(train_s)), replace=False)
            ls = losses(model, make_batch([train_s[i] for i in idx], rng, model.config))
            opt.zero_grad()
            ls["total"].backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            opt.step()
            step += 1
            bar.update(1)
            row = {"step": step, "time_s": round(time.perf_counter() - t0, 1),
                   **{k: round(float(v.detach()), 5) for k, v in ls.items()}}
            if step % log_every == 0 or step == 1:
                if val_batch is not None:
                    model.eval()
                    with torch.no_grad():
                        row["val"] = {k: round(float(v), 5) for k, v in losses(model, val_batch).items()}
                history.append(row)
                bar.set_postfix(loss=f"{row['total']:.3f}", val=f"{row.get('val', {}).get('total', float('nan')):.3f}")
                if log:
                    log.write(json.dumps(row) + "\n")
                    log.flush()
    finally:
        bar.close()
        if log:
            log.close()
    meta = {"steps": step, "train_time_s": round(time.perf_counter() - t0, 1), "train_scenes": len(train_s),
            "val_scenes": len(val_s), "batch_size": batch_size, "lr": lr, "seed": seed,
            "data": str(data) if isinstance(data, (str, Path)) else "in memory",
            "first": history[0] if history else None, "last": history[-1] if history else None}
    save_liegrasp(out, model, meta)
    return {**meta, "history": history}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="data/diffusion", help="folder of data_gen scene_*.npz files")
    ap.add_argument("--out", required=True, help="checkpoint to write")
    ap.add_argument("--log", default=None, help="JSONL loss log (default: OUT with .log.jsonl)")
    ap.add_argument("--minutes", type=float, default=15.0, help="wall-clock budget")
    ap.add_argument("--steps", type=int, default=None, help="stop after this many steps (if sooner)")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--val-scenes", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-transformer", action="store_true", help="plain PointNet++ (the paper's ablation)")
    a = ap.parse_args(argv)
    log = a.log or str(Path(a.out).with_suffix(".log.jsonl"))
    Path(log).unlink(missing_ok=True)
    meta = train(a.data, a.out, a.minutes, a.steps, a.batch_size, a.lr, a.val_scenes, a.seed, a.threads,
                 {"use_transformer": not a.no_transformer}, log)
    meta.pop("history")
    print(json.dumps(meta, indent=1))


if __name__ == "__main__":
    main()
