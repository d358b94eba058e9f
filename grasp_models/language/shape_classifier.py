"""The seen-category shape classifier: a small MLP, shape descriptor → seen category.

Step 2 of the zero-shot shape grounding (:mod:`grasp_models.language.shape_grounding`): trained on objects
of seen-split scenes only, to the catalogue's seen categories only (can, bottle, box, mug, …), with the
simulator's segmentation (``python -m grasp_models.language.fit_shape_classifier``). The shipped file is
:data:`CHECKPOINT` (JSON).
"""

from __future__ import annotations

import functools
import itertools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasp_models.checkpoint_file import CHECKPOINT_DIR, missing_file_error, record_loaded
from grasp_models.language.shape_descriptor import DESCRIPTOR_NAMES

CHECKPOINT = CHECKPOINT_DIR / "shape_classifier_v2.json"
REGENERATE_COMMAND = "python -m grasp_models.language.fit_shape_classifier"
FORMATS = ("graspenvs shape classifier v1", "graspenvs shape classifier v2")  # v1: no hidden layer
HIDDEN = (128,)        # units per hidden ReLU layer of :func:`train` (chosen on held-out seen scenes, docs/models.md)
WEIGHT_DECAY = 1.0     # AdamW's decoupled weight decay of :func:`train`: keeps the probabilities calibrated
TRAIN_STEPS = 1000     # full-batch AdamW steps of :func:`train`


@dataclass(frozen=True)
class ShapeClassifier:
    """Standardised descriptor → ``hidden`` ReLU layers → softmax over the seen categories (no hidden
    layer: multinomial logistic regression)."""

    categories: tuple[str, ...]
    mean: np.ndarray     # (D,)
    std: np.ndarray      # (D,)
    weight: np.ndarray   # (H, C): the output layer (H = D without hidden layers)
    bias: np.ndarray     # (C,)
    hidden: tuple[tuple[np.ndarray, np.ndarray], ...] = ()  # (weight (in, out), bias (out,)) per layer

    def predict_proba(self, descriptors: np.ndarray) -> np.ndarray:
        """(N, C) category probabilities of (N, D) descriptors."""
        x = (np.atleast_2d(descriptors) - self.mean) / self.std
        for w, b in self.hidden:
            x = np.maximum(x @ w + b, 0.0)
        logits = x @ self.weight + self.bias
        logits -= logits.max(axis=1, keepdims=True)
        e = np.exp(logits)
        return e / e.sum(axis=1, keepdims=True)

    def save(self, path: str | Path, meta: dict | None = None) -> None:
        Path(path).write_text(json.dumps({
            "format": FORMATS[1], "descriptor": list(DESCRIPTOR_NAMES),
            "categories": list(self.categories), "mean": self.mean.tolist(), "std": self.std.tolist(),
            "hidden": [{"weight": w.tolist(), "bias": b.tolist()} for w, b in self.hidden],
            "coefficients": self.weight.tolist(), "bias": self.bias.tolist(), "meta": meta or {}}))

    @classmethod
    def load(cls, path: str | Path = CHECKPOINT) -> ShapeClassifier:
        """Read a file written by :meth:`save` (or a v1 file, without hidden layers); ``FileNotFoundError``
        when there is no file (for the shipped one: reinstall), ``ValueError`` naming the file when it is
        corrupt (regenerate it)."""
        if not Path(path).is_file():
            raise missing_file_error("shape classifier", path, f"write one with `{REGENERATE_COMMAND}`")
        try:
            d = json.loads(Path(path).read_text())
            if d.get("format") not in FORMATS or d["descriptor"] != list(DESCRIPTOR_NAMES):
                raise ValueError("unknown format or descriptor")
            hidden = tuple((np.asarray(h["weight"], float), np.asarray(h["bias"], float)) for h in d.get("hidden", []))
            out = cls(tuple(d["categories"]), np.asarray(d["mean"], float), np.asarray(d["std"], float),
                      np.asarray(d["coefficients"], float), np.asarray(d["bias"], float), hidden)
            c, width = len(out.categories), len(DESCRIPTOR_NAMES)
            for w, b in hidden:
                if w.ndim != 2 or w.shape[0] != width or b.shape != (w.shape[1],):
                    raise ValueError("hidden layer shapes do not fit")
                width = w.shape[1]
            arrays = (out.mean, out.std, out.weight, out.bias, *(a for layer in hidden for a in layer))
            if out.weight.shape != (width, c) or out.bias.shape != (c,) or out.mean.shape != (len(DESCRIPTOR_NAMES),) \
                    or out.std.shape != out.mean.shape or not all(np.isfinite(a).all() for a in arrays):
                raise ValueError("array shapes or values do not fit")
        except (OSError, KeyError, TypeError, ValueError, json.JSONDecodeError) as exc:
            raise ValueError(f"shape classifier {path} is unreadable or corrupt ({exc}); regenerate it with "
                             f"`{REGENERATE_COMMAND}`") from exc
        record_loaded(path)
        return out


def train(descriptors: np.ndarray, labels: list[str], hidden: tuple[int, ...] = HIDDEN, steps: int = TRAIN_STEPS,
          weight_decay: float = WEIGHT_DECAY, lr: float = 1e-2, seed: int = 0) -> ShapeClassifier:
    """Fit :class:`ShapeClassifier` by full-batch AdamW on the cross-entropy, float64 on the CPU, torch
    initialisation from ``seed``: the same data gives the same classifier."""
    import torch

    x = np.asarray(descriptors, dtype=np.float64)
    cats = tuple(sorted(set(labels)))
    y = torch.tensor([cats.index(s) for s in labels])
    mean, std = x.mean(0), x.std(0) + 1e-6
    xs = torch.from_numpy((x - mean) / std)
    gen = torch.Generator().manual_seed(seed)
    sizes = [x.shape[1], *hidden, len(cats)]
    layers = []
    for a, b in itertools.pairwise(sizes):
        w = torch.empty(a, b, dtype=torch.float64)
        torch.nn.init.kaiming_uniform_(w.T, a=5 ** 0.5, generator=gen)  # nn.Linear's weight initialisation; biases start at 0
        layers.append((w.requires_grad_(), torch.zeros(b, dtype=torch.float64, requires_grad=True)))
    opt = torch.optim.AdamW([t for layer in layers for t in layer], lr=lr, weight_decay=weight_decay)
    for _ in range(steps):
        h = xs
        for i, (w, b) in enumerate(layers):
            h = h @ w + b
            if i < len(layers) - 1:
                h = torch.relu(h)
        loss = torch.nn.functional.cross_entropy(h, y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    arrays = [(w.detach().numpy().copy(), b.detach().numpy().copy()) for w, b in layers]
    return ShapeClassifier(cats, mean, std, *arrays[-1], tuple(arrays[:-1]))


def shipped_classifier() -> ShapeClassifier:
    """The shipped classifier (:data:`CHECKPOINT`), read once per process (and recorded at every use,
    :func:`grasp_models.checkpoint_file.record_loaded`)."""
    clf = _load_shipped()
    record_loaded(CHECKPOINT)
    return clf


@functools.cache
def _load_shipped() -> ShapeClassifier:
    return ShapeClassifier.load(CHECKPOINT)
