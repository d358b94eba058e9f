"""Checkpoint file format of the diffusion grasp model: format tag + version + config + weights + hash.

A file is a ``torch.save`` dict with ``format`` (``FORMAT``), ``version`` (``VERSION``), ``config`` (the
model config dict), ``state_dict``, ``sha256`` (of the weights, see :func:`weights_digest`) and ``meta``
(training summary). :func:`load_model` refuses anything else with an error that says how to regenerate.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import torch

from grasp_models.diffusion.model import DiffusionGraspModel

FORMAT = "graspenvs-diffusion-grasp-model"
VERSION = 1
DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "diffusion_v1.pt"
REGENERATE_HINT = ("regenerate it with `python -m grasp_models.diffusion.data_gen --out data/diffusion` then "
                   "`python -m grasp_models.diffusion.train --data data/diffusion --out <checkpoint>`, "
                   "or restore the shipped file with `git checkout grasp_models/checkpoints/diffusion_v1.pt`")


def weights_digest(state_dict: dict[str, torch.Tensor]) -> str:
    """SHA-256 over the parameter names, shapes, dtypes and bytes, in sorted-name order."""
    h = hashlib.sha256()
    for k in sorted(state_dict):
        t = state_dict[k].detach().cpu().contiguous()
        h.update(k.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(str(t.dtype).encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def save_checkpoint(path: str | Path, model: DiffusionGraspModel, meta: dict[str, Any] | None = None) -> str:
    """Write ``model`` to ``path``; returns the weights digest."""
    sd = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    digest = weights_digest(sd)
    payload = {"format": FORMAT, "version": VERSION, "config": model.config, "state_dict": sd,
               "sha256": digest, "meta": meta or {}}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, path)
    return digest


def load_checkpoint(path: str | Path | None = None) -> tuple[DiffusionGraspModel, dict[str, Any]]:
    """Load a checkpoint (default: the shipped ``diffusion_v1.pt``) → (model in eval mode, meta).

    Raises:
        FileNotFoundError: no file at ``path``.
        RuntimeError: the file is not a readable torch file (truncated / corrupt), or its weights do not
            match the stored hash.
        ValueError: a readable file that is not a diffusion-grasp checkpoint of this format version, or
            whose weights do not fit its config.
    """
    path = Path(DEFAULT_CHECKPOINT if path is None else path)
    if not path.is_file():
        raise FileNotFoundError(f"diffusion grasp checkpoint {path} not found; {REGENERATE_HINT}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for damaged zips / pickles
        raise RuntimeError(f"diffusion grasp checkpoint {path} is corrupt or not a torch file "
                           f"({type(exc).__name__}: {exc}); {REGENERATE_HINT}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{path} is not a diffusion grasp checkpoint (expected format tag {FORMAT!r}); "
                         f"{REGENERATE_HINT}")
    if payload.get("version") != VERSION:
        raise ValueError(f"{path} has checkpoint format version {payload.get('version')!r}, this code reads "
                         f"version {VERSION}; {REGENERATE_HINT}")
    sd = payload["state_dict"]
    if weights_digest(sd) != payload.get("sha256"):
        raise RuntimeError(f"diffusion grasp checkpoint {path}: weights do not match the stored SHA-256 "
                           f"(file damaged or edited); {REGENERATE_HINT}")
    model = DiffusionGraspModel(payload["config"])
    try:
        model.load_state_dict(sd, strict=True)
    except RuntimeError as exc:
        raise ValueError(f"diffusion grasp checkpoint {path}: weights do not fit its config ({exc}); "
                         f"{REGENERATE_HINT}") from exc
    model.eval()
    return model, dict(payload.get("meta", {}))
