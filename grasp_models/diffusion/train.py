"""Train the diffusion grasp model on ``data_gen`` scenes (CPU, 2 threads), top to bottom.

Stage 1 — fixed encoder: multi-view MAE (Chamfer of masked patches + 0.1 · InfoNCE between two views of a
scene; the 0.1 keeps the reconstruction dominant, InfoNCE is ~log(batch) in size). Then frozen, and its
outputs are cached for every sample.
Stage 2 — everything else (colour encoder, point head, GCD, LCD, HGF, VAE, graspability head) on
L_GCD + 0.8 L_LCD + 1.0 L_harm + 0.5 L_ELBO.

Both stages: AdamW, lr 1e-3 with 100 warm-up steps and cosine decay to 1e-4, gradient-norm clip 1.0.
Every ``--log-every`` steps one JSON line per stage goes to the log (``<out>.log.jsonl`` by default).

Run::

    python -m grasp_models.diffusion.train --data data/diffusion --out grasp_models/checkpoints/diffusion_v1.pt
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from grasp_models.diffusion.checkpoint import save_checkpoint
from grasp_models.diffusion.dataset import SceneSample, load_scenes, make_samples
from grasp_models.diffusion.encoder import MultiViewMAE
from grasp_models.diffusion.model import DiffusionGraspModel

CONFIG_PATH = Path(__file__).with_name("config.json")
CONTRASTIVE_WEIGHT = 0.1


def load_config(path: str | Path | None = None, **overrides: Any) -> dict[str, Any]:
    cfg = json.loads(Path(path or CONFIG_PATH).read_text())
    cfg.update(overrides)
    return cfg


def _lr(step: int, total: int, base: float = 1e-3, floor: float = 1e-4, warmup: int = 100) -> float:
    if step < warmup:
        return base * (step + 1) / warmup
    p = (step - warmup) / max(total - warmup, 1)
    return floor + 0.5 * (base - floor) * (1 + math.cos(math.pi * min(p, 1.0)))


def _optimise(opt: torch.optim.Optimizer, params: list[torch.Tensor], loss: torch.Tensor, lr: float) -> None:
    """One AdamW step at learning rate ``lr`` with the gradient norm clipped to 1.0 (both stages)."""
    for g in opt.param_groups:
        g["lr"] = lr
    opt.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(params, 1.0)
    opt.step()


def _stack_views(samples: list[SceneSample], rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    a, b = [], []
    for s in samples:
        i, j = rng.choice(len(s.views), size=2, replace=False)
        a.append(s.views[i])
        b.append(s.views[j])
    return torch.from_numpy(np.stack(a)), torch.from_numpy(np.stack(b))


def cache_features(model: DiffusionGraspModel, samples: list[SceneSample], batch: int = 32) -> list[dict]:
    """Frozen-encoder outputs per sample (tensors without the batch dimension)."""
    out: list[dict] = []
    for s0 in range(0, len(samples), batch):
        x = torch.from_numpy(np.stack([s.x for s in samples[s0: s0 + batch]]))
        f = model.frozen_features(x)
        out.extend({k: v[i] for k, v in f.items()} for i in range(len(x)))
    return out


def make_batch(samples: list[SceneSample], feats: list[dict], idx: np.ndarray, grasps: int,
               rng: np.random.Generator) -> dict[str, Any]:
    """Stack samples ``idx``; ``grasps`` labelled grasps drawn per sample (with replacement if fewer)."""
    anchors, gv, lab = [], [], []
    for i in idx:
        s = samples[i]
        g = rng.choice(len(s.anchors), size=grasps, replace=len(s.anchors) < grasps)
        anchors.append(s.anchors[g])
        gv.append(s.grasps[g])
        lab.append(s.labels[g])
    return {
        "x": torch.from_numpy(np.stack([samples[i].x for i in idx])),
        "nbrs": torch.from_numpy(np.stack([samples[i].nbrs for i in idx])),
        "point_label": torch.from_numpy(np.stack([samples[i].point_label for i in idx])),
        "anchors": torch.from_numpy(np.stack(anchors)),
        "grasps": torch.from_numpy(np.stack(gv)),
        "labels": torch.from_numpy(np.stack(lab)),
        "grasp_mask": torch.ones(len(idx), grasps, dtype=torch.bool),
        "feats": {k: torch.stack([feats[i][k] for i in idx]) for k in feats[0]},
        **({"text": {k: torch.from_numpy(np.stack([samples[i].text[k] for i in idx]))
                     for k in ("embedding", "match", "negative", "target", "segment")}}
           if samples[idx[0]].text is not None else {}),
    }


def init_from(model: DiffusionGraspModel, state: dict[str, torch.Tensor]) -> list[str]:
    """Copy the weights of another checkpoint's ``state`` into ``model`` where they fit; returns the
    names that were widened. A weight whose input dimension grew (a language-conditioned model's
    point head, GCD condition layers: the text inputs are appended last) gets the old columns and
    zeros for the new ones, so the widened model starts as the old one with the text ignored."""
    own = model.state_dict()
    widened = []
    for k, v in state.items():
        if k not in own:
            continue
        if own[k].shape == v.shape:
            own[k] = v.clone()
        elif v.dim() == 2 and own[k].shape[0] == v.shape[0] and own[k].shape[1] > v.shape[1]:
            w = torch.zeros_like(own[k])
            w[:, : v.shape[1]] = v
            own[k] = w
            widened.append(k)
        else:
            raise ValueError(f"cannot initialise {k}: shape {tuple(v.shape)} does not fit {tuple(own[k].shape)}")
    model.load_state_dict(own)
    return widened


def train(samples: list[SceneSample], cfg: dict[str, Any], mae_steps: int, steps: int, batch: int = 16,
          grasps: int = 32, seed: int = 0, log=None, max_minutes: float | None = None,
          val_samples: list[SceneSample] | None = None, log_every: int = 25,
          encoder_state: dict | None = None, max_minutes_mae: float | None = None,
          after_stage1=None, init_state: dict | None = None,
          lr: float = 1e-3) -> tuple[DiffusionGraspModel, dict[str, Any]]:
    """Run both stages; returns (model in eval mode, summary). ``log(record_dict)`` gets the log lines.

    ``max_minutes_mae`` / ``max_minutes`` cap the wall time of stage 1 / stage 2 (the step count then is
    what fitted). ``encoder_state`` (a stage-1 encoder ``state_dict``) skips stage 1 — used for ablations
    that share the fixed encoder. ``init_state`` (a whole model's ``state_dict``, e.g. the unconditioned
    ``diffusion_v1``) initialises every weight that fits (:func:`init_from`) and skips stage 1: the
    fine-tuning of a language-conditioned model. ``lr``: stage 2's peak learning rate.
    ``after_stage1(model)`` is called once the encoder is frozen.
    """
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    gen = torch.Generator()
    gen.manual_seed(seed)
    log = log or (lambda rec: None)
    model = DiffusionGraspModel(cfg)
    summary: dict[str, Any] = {}
    if init_state is not None:
        summary["widened"] = init_from(model, init_state)
        encoder_state = model.encoder.state_dict()
    summary["samples"] = len(samples)
    batch = min(batch, len(samples))

    # ---------------- stage 1: multi-view MAE pre-training of the fixed encoder
    t0 = time.perf_counter()
    mcfg = cfg["mae"]
    done = 0
    if encoder_state is not None:
        model.encoder.load_state_dict(encoder_state)
    else:
        mae = MultiViewMAE(model.encoder, mcfg["points_per_patch"], mcfg["temperature"])
        opt = torch.optim.AdamW(mae.parameters(), lr=1e-3, weight_decay=1e-4)
        for step in range(mae_steps):
            if max_minutes_mae is not None and time.perf_counter() - t0 > 60 * max_minutes_mae:
                break
            idx = rng.choice(len(samples), size=batch, replace=False)
            va, vb = _stack_views([samples[i] for i in idx], rng)
            ratio = float(rng.uniform(mcfg["mask_ratio_min"], mcfg["mask_ratio_max"]))
            terms = mae(va, vb, ratio, gen)
            _optimise(opt, list(mae.parameters()), terms["chamfer"] + CONTRASTIVE_WEIGHT * terms["contrastive"],
                      _lr(step, mae_steps))
            done = step + 1
            if step % log_every == 0 or step == mae_steps - 1:
                log({"stage": "mae", "step": step, "chamfer": float(terms["chamfer"].detach()),
                     "contrastive": float(terms["contrastive"].detach()), "mask_ratio": round(ratio, 3),
                     "time_s": round(time.perf_counter() - t0, 1)})
    summary["mae_steps"] = done
    summary["mae_time_s"] = round(time.perf_counter() - t0, 1)
    for p in model.encoder.parameters():
        p.requires_grad_(False)
    if after_stage1 is not None:
        after_stage1(model)

    # ---------------- stage 2: the diffusion hierarchy + VAE on the frozen features
    t1 = time.perf_counter()
    feats = cache_features(model, samples)
    val_feats = cache_features(model, val_samples) if val_samples else None
    params = [p for n, p in model.named_parameters() if not n.startswith("encoder.")]
    opt = torch.optim.AdamW(params, lr=1e-3, weight_decay=1e-4)
    model.train()
    last: dict[str, float] = {}
    done = 0
    for step in range(steps):
        if max_minutes is not None and time.perf_counter() - t1 > 60 * max_minutes:
            break
        idx = rng.choice(len(samples), size=batch, replace=False)
        terms = model.loss(make_batch(samples, feats, idx, grasps, rng), gen)
        _optimise(opt, params, terms["total"], _lr(step, steps, base=lr, floor=0.1 * lr))
        done = step + 1
        last = {k: float(v.detach()) for k, v in terms.items()}
        if step % log_every == 0 or step == steps - 1:
            rec = {"stage": "diffusion", "step": step, **{k: round(v, 5) for k, v in last.items()},
                   "time_s": round(time.perf_counter() - t1, 1)}
            if val_feats and (step % (10 * log_every) == 0 or step == steps - 1):
                rec["val"] = evaluate(model, val_samples, val_feats, grasps, seed)
            log(rec)
    model.eval()
    summary.update(steps=done, stage2_time_s=round(time.perf_counter() - t1, 1), final_losses=last)
    if val_feats:
        summary["val"] = evaluate(model, val_samples, val_feats, grasps, seed)
    return model, summary


@torch.no_grad()
def evaluate(model: DiffusionGraspModel, samples: list[SceneSample], feats: list[dict], grasps: int,
             seed: int) -> dict[str, float]:
    """Mean stage-2 loss terms over ``samples`` with fixed noise (a validation figure)."""
    was = model.training
    model.eval()
    rng = np.random.default_rng(seed + 1)
    gen = torch.Generator()
    gen.manual_seed(seed + 1)
    acc: dict[str, float] = {}
    n = 0
    for s0 in range(0, len(samples), 16):
        idx = np.arange(s0, min(s0 + 16, len(samples)))
        terms = model.loss(make_batch(samples, feats, idx, grasps, rng), gen)
        for k, v in terms.items():
            acc[k] = acc.get(k, 0.0) + float(v.detach()) * len(idx)
        n += len(idx)
    model.train(was)
    return {k: round(v / n, 5) for k, v in acc.items()}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", nargs="+", default=["data/diffusion"],
                    help="scene folders (diffusion data_gen or evaluator data_gen files); the validation "
                         "scenes are the first --val-frac of the first folder")
    ap.add_argument("--out", default="grasp_models/checkpoints/diffusion_v1.pt")
    ap.add_argument("--config", default=None, help="config JSON (default: grasp_models/diffusion/config.json)")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=JSON",
                    help='config overrides, e.g. latent_mode=\'"fixed_only"\' use_hgf=false')
    ap.add_argument("--encoder-from", default=None, help="reuse the fixed encoder of this checkpoint (skip stage 1)")
    ap.add_argument("--init-from", default=None,
                    help="initialise every fitting weight from this checkpoint and skip stage 1 (fine-tuning, e.g. "
                         "a language-conditioned model from diffusion_v1: --set 'text={\"dim\": 64}')")
    ap.add_argument("--lr", type=float, default=1e-3, help="stage-2 peak learning rate (cosine to a tenth)")
    ap.add_argument("--mae-steps", type=int, default=1500)
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--grasps", type=int, default=32, help="labelled grasps per scene sample in a batch")
    ap.add_argument("--per-scene", type=int, default=2, help="random point samples per scene")
    ap.add_argument("--val-frac", type=float, default=0.05)
    ap.add_argument("--max-minutes-mae", type=float, default=None, help="wall-time cap of stage 1")
    ap.add_argument("--max-minutes", type=float, default=None, help="wall-time cap of stage 2")
    ap.add_argument("--save-encoder", default=None,
                    help="also write a checkpoint right after stage 1 (for --encoder-from of ablation runs)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--log", default=None, help="JSONL log (default: <out without .pt>.log.jsonl)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    cfg = load_config(args.config, **{k: json.loads(v) for k, v in (s.split("=", 1) for s in args.set)})
    t0 = time.perf_counter()
    first = load_scenes(args.data[0])
    n_val = round(args.val_frac * len(first))
    val_scenes = first[:n_val]
    train_scenes = first[n_val:] + [s for folder in args.data[1:] for s in load_scenes(folder)]
    samples = make_samples(train_scenes, cfg, args.per_scene, args.seed)
    val = make_samples(val_scenes, cfg, 1, args.seed + 10_000) if val_scenes else None
    prep_s = time.perf_counter() - t0
    out = Path(args.out)
    log_path = Path(args.log) if args.log else out.with_suffix(".log.jsonl")
    log_path.parent.mkdir(parents=True, exist_ok=True)
    encoder_state = init_state = None
    if args.init_from:
        from grasp_models.diffusion.checkpoint import load_checkpoint

        init_state = load_checkpoint(args.init_from)[0].state_dict()
    if args.encoder_from:
        from grasp_models.diffusion.checkpoint import load_checkpoint

        encoder_state = load_checkpoint(args.encoder_from)[0].encoder.state_dict()
    with log_path.open("w") as fh:
        def log(rec):
            fh.write(json.dumps(rec) + "\n")
            fh.flush()
            print(json.dumps(rec), flush=True)

        def after_stage1(m):
            if args.save_encoder:
                save_checkpoint(args.save_encoder, m, {"stage": "encoder only"})

        model, summary = train(samples, cfg, args.mae_steps, args.steps, args.batch, args.grasps, args.seed, log,
                               args.max_minutes, val, encoder_state=encoder_state,
                               max_minutes_mae=args.max_minutes_mae, after_stage1=after_stage1,
                               init_state=init_state, lr=args.lr)
        data_summary = Path(args.data[0]) / "summary.json"
        summary.update(train_scenes=len(train_scenes), val_scenes=len(val_scenes), prep_time_s=round(prep_s, 1),
                       total_time_s=round(time.perf_counter() - t0, 1), threads=args.threads, seed=args.seed,
                       parameters=sum(p.numel() for p in model.parameters()),
                       encoder_from=args.encoder_from, init_from=args.init_from, lr=args.lr, data_folders=args.data,
                       data=json.loads(data_summary.read_text()) if data_summary.exists() else None)
        log({"stage": "summary", **summary})
    digest = save_checkpoint(out, model, summary)
    print(f"saved {out} ({out.stat().st_size / 1e6:.2f} MB, sha256 {digest[:12]}); log {log_path}")


if __name__ == "__main__":
    main()
