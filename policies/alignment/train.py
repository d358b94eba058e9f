"""Behaviour cloning of the alignment policy from the oracle's labels (:mod:`policies.alignment.data`).

Loss per decision: −log Σ_{i ∈ positives} softmax(logits)_i (put the probability on *some* acceptable
candidate) + ``choice_weight`` · cross-entropy of the oracle's own pick (its best-scored positive, so
the policy also learns which acceptable candidate the oracle prefers). Each step draws a batch of
decisions, and for each a fresh random subset of ``num_points`` of the scene's stored points; for
:data:`COLOUR_WORD_DROPOUT` of the decisions that name a colour the text input is the clause without
its colour word — a place clause gets the neutral reference "the object" instead — while the colour
match stays, so the network learns to find colours through the match.
Scenes are split into train / validation by seed (every ``val_every``-th scene is held out);
validation reports the share of decisions whose arg-max is a positive, per task.

Run (CPU, ≈ 10 min)::

    python -m policies.alignment.train --data data/alignment --out policies/checkpoints/alignment_v1.pt

``--init CHECKPOINT`` fine-tunes that checkpoint's network (its config wins) instead of starting from
random weights.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from grasp_models.language.grounding import (
    TEXT_FEATURES,
    colour_distance,
    colour_features,
    seen_projection,
    without_colour_words,
)
from policies.alignment.checkpoint import save_checkpoint
from policies.alignment.model import AlignmentNet

DEFAULT_CONFIG = {"dim": 64, "heads": 4, "neighbours": 8, "num_points": 512}
# Share of the training decisions naming a colour whose text input is the projection of the clause
# without its colour word (place clauses: with the neutral reference "the object"; see
# grounding.without_colour_words); the colour match stays, so the network learns to find the colour
# through it — what carries over to colour words and object names of the unseen split. 0.5 goes with
# the neutral reference; not tuned further (the earlier 0.3 and its figure: docs/results.md).
COLOUR_WORD_DROPOUT = 0.5


class BCData:
    """All scene files of a folder in memory: scenes (padded proposals, points) and their decisions."""

    def __init__(self, files: list[Path], k: int = 64):
        if not files:
            raise FileNotFoundError("no scene files (pick_*.npz / place_*.npz): run python -m policies.alignment.data")
        props, pmask, pts, ptmask, tasks = [], [], [], [], []
        self.scene, self.emb, self.emb_nocolour, self.pos, self.choice = [], [], [], [], []
        self.delta_e, self.has_colour = [], []
        projection = seen_projection()
        for s, f in enumerate(files):
            d = np.load(f)
            n = len(d["proposals"])
            p = np.zeros((k, d["proposals"].shape[1]), np.float32)
            p[:n] = d["proposals"]
            m = np.zeros(k, np.float32)
            m[:n] = 1
            props.append(p)
            pmask.append(m)
            pts.append(d["points"])
            ptmask.append(d["point_mask"])
            tasks.append(str(d["task"]))
            for text, pos, c in zip(d["texts"], d["positives"], d["choices"]):
                pp = np.zeros(k, np.float32)
                pp[:n] = pos
                self.scene.append(s)
                self.emb.append(projection.project(str(text)))
                self.emb_nocolour.append(projection.project(without_colour_words(str(text))))
                de = colour_distance(d["points"][:, 3:], str(text))
                self.has_colour.append(de is not None)
                self.delta_e.append(np.zeros(len(d["points"]), np.float16) if de is None else de.astype(np.float16))
                self.pos.append(pp)
                self.choice.append(int(c))
        self.props, self.pmask = torch.tensor(np.stack(props)), torch.tensor(np.stack(pmask))
        self.points, self.point_mask = torch.tensor(np.stack(pts)), torch.tensor(np.stack(ptmask))
        self.tasks = np.array(tasks)
        self.scene, self.choice = torch.tensor(self.scene), torch.tensor(self.choice)
        self.emb, self.pos = torch.tensor(np.stack(self.emb)), torch.tensor(np.stack(self.pos))
        self.emb_nocolour = torch.tensor(np.stack(self.emb_nocolour))
        self.delta_e = torch.tensor(np.stack(self.delta_e))          # (D, stored points) float16
        self.has_colour = torch.tensor(self.has_colour, dtype=torch.float32)

    def __len__(self) -> int:
        return len(self.scene)

    def batch(self, idx: torch.Tensor, num_points: int, gen: torch.Generator, colour_dropout: float = 0.0):
        """Network inputs, positives and choices of decisions ``idx`` with a fresh point subset each.

        ``colour_dropout``: share of the decisions given the colour-less text (:data:`COLOUR_WORD_DROPOUT`).
        """
        s = self.scene[idx]
        stored = self.points.shape[1]
        sub = torch.stack([torch.randperm(stored, generator=gen)[:num_points] for _ in range(len(idx))])
        pts = torch.gather(self.points[s], 1, sub[..., None].expand(-1, -1, 6))
        ptm = torch.gather(self.point_mask[s], 1, sub)
        colour = colour_features(torch.gather(self.delta_e[idx].float(), 1, sub), ptm, self.has_colour[idx])
        emb = self.emb[idx]
        if colour_dropout > 0:
            drop = (torch.rand(len(idx), generator=gen) < colour_dropout) & (self.has_colour[idx] > 0.5)
            emb = torch.where(drop[:, None], self.emb_nocolour[idx], emb)
        return (self.props[s], self.pmask[s], pts, ptm, emb, colour), self.pos[idx], self.choice[idx]


def bc_loss(logits: torch.Tensor, positives: torch.Tensor, choice: torch.Tensor, choice_weight: float = 0.5):
    """Set NLL over the positives + ``choice_weight`` × CE of the oracle's choice (see the module doc)."""
    logp = torch.log_softmax(logits, dim=-1)
    set_nll = -torch.logsumexp(logp.masked_fill(positives < 0.5, float("-inf")), dim=-1)
    ce = -logp.gather(1, choice[:, None]).squeeze(1)
    return (set_nll + choice_weight * ce).mean()


@torch.no_grad()
def evaluate(net: AlignmentNet, data: BCData, idx: torch.Tensor, num_points: int, seed: int = 0) -> dict[str, float]:
    """Share of decisions whose arg-max is a positive, per task and overall, and the mean loss."""
    net.eval()
    gen = torch.Generator().manual_seed(seed)
    hits, losses = [], []
    for chunk in idx.split(64):
        x, pos, ch = data.batch(chunk, num_points, gen)
        logits = net(*x)
        losses.append(bc_loss(logits, pos, ch).item() * len(chunk))
        hits.append(pos.gather(1, logits.argmax(-1, keepdim=True)).squeeze(1))
    net.train()
    hit = torch.cat(hits).numpy()
    tasks = data.tasks[data.scene[idx].numpy()]
    out = {"loss": float(np.sum(losses) / max(len(idx), 1)), "top1_positive": float(hit.mean())}
    for t in sorted(set(tasks)):
        out[f"top1_positive_{t}"] = float(hit[tasks == t].mean())
    return out


def train(data_dir: str | Path, out: str | Path | None, steps: int = 3000, batch_size: int = 32, lr: float = 1e-3,
          seed: int = 0, val_every: int = 10, threads: int | None = None, config: dict | None = None,
          log_every: int = 100, colour_dropout: float = COLOUR_WORD_DROPOUT,
          init: str | Path | None = None) -> tuple[AlignmentNet, list[dict]]:
    """Train on every scene file in ``data_dir``; write the checkpoint to ``out`` (unless None).
    ``init``: a checkpoint to fine-tune (its network config replaces ``config``'s).

    Returns the network and the log (one dict per ``log_every`` steps: train loss, validation metrics).
    """
    if threads:
        torch.set_num_threads(threads)
    torch.manual_seed(seed)
    cfg = {**DEFAULT_CONFIG, **(config or {}), "text_features": TEXT_FEATURES}
    start, init_meta = None, None
    if init is not None:
        from policies.alignment.checkpoint import load_checkpoint

        start, init_cfg, init_meta = load_checkpoint(init)
        cfg.update(init_cfg)
    files = sorted(Path(data_dir).glob("p*_*.npz"))
    if not files:
        raise SystemExit(f"no scene files (p*_*.npz) in {data_dir}; make them with `python -m policies.alignment.data`")
    data = BCData(files)
    scene_val = np.array([i % val_every == val_every - 1 for i in range(len(files))])
    is_val = torch.tensor(scene_val[data.scene.numpy()])
    train_idx, val_idx = torch.nonzero(~is_val).squeeze(1), torch.nonzero(is_val).squeeze(1)
    net = AlignmentNet(cfg["dim"], cfg["heads"], cfg["neighbours"]) if start is None else start.train()
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.1)
    gen = torch.Generator().manual_seed(seed)
    log, running, t0 = [], [], time.perf_counter()
    if start is not None and len(val_idx):  # where the fine-tune starts from, on the same held-out scenes
        log.append({"step": 0, **{f"val_{k}": v for k, v in evaluate(net, data, val_idx, cfg["num_points"]).items()}})
        print(json.dumps(log[-1]), flush=True)
    for step in range(1, steps + 1):
        pick = train_idx[torch.randint(len(train_idx), (batch_size,), generator=gen)]
        x, pos, ch = data.batch(pick, cfg["num_points"], gen, colour_dropout)
        loss = bc_loss(net(*x), pos, ch)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        sched.step()
        running.append(loss.item())
        if step % log_every == 0 or step == steps:
            entry = {"step": step, "train_loss": float(np.mean(running)), "time_s": round(time.perf_counter() - t0, 1)}
            if len(val_idx) and (step % (log_every * 5) == 0 or step == steps):
                entry.update({f"val_{k}": v for k, v in evaluate(net, data, val_idx, cfg["num_points"]).items()})
            running = []
            log.append(entry)
            print(json.dumps(entry), flush=True)
    meta = {"steps": steps, "batch_size": batch_size, "lr": lr, "seed": seed, "scenes": len(files),
            "colour_word_dropout": colour_dropout,
            "decisions": len(data), "train_decisions": len(train_idx), "val_decisions": len(val_idx),
            "final": log[-1] if log else {}, "wall_time_s": round(time.perf_counter() - t0, 1),
            **({"init": str(init), "init_meta": init_meta} if init is not None else {})}
    if out is not None:
        save_checkpoint(out, net, cfg, meta)
        Path(out).with_suffix(".log.jsonl").write_text("".join(json.dumps(e) + "\n" for e in log))
    return net, log


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="data/alignment")
    ap.add_argument("--out", default="policies/checkpoints/alignment_v1.pt")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument("--num-points", type=int, default=DEFAULT_CONFIG["num_points"])
    ap.add_argument("--init", default=None, help="checkpoint to fine-tune (default: train from random weights)")
    ap.add_argument("--colour-dropout", type=float, default=COLOUR_WORD_DROPOUT,
                    help="how often a decision naming a colour is given the clause without its colour word, "
                         f"0 to 1 (default {COLOUR_WORD_DROPOUT})")
    args = ap.parse_args(argv)
    if not 0.0 <= args.colour_dropout <= 1.0:
        ap.error(f"--colour-dropout must lie in [0, 1], got {args.colour_dropout}")
    train(args.data, args.out, args.steps, args.batch_size, args.lr, args.seed, threads=args.threads,
          config={"num_points": args.num_points}, init=args.init, colour_dropout=args.colour_dropout)


if __name__ == "__main__":
    main()
