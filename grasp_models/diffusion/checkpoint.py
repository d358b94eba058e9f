"""Checkpoint file format of the diffusion grasp model: format tag + version + config + weights + hash.

A file is a ``torch.save`` dict with ``format`` (``FORMAT``), ``version`` (``VERSION``), ``config`` (the
model config dict), ``state_dict``, ``sha256`` (of the weights, see :func:`weights_digest`) and ``meta``
(training summary). :func:`load_model` refuses anything else with an error that says how to regenerate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from grasp_models.checkpoint_file import load_module, weights_digest, write_checkpoint
from grasp_models.diffusion.model import DiffusionGraspModel

__all__ = ["load_checkpoint", "save_checkpoint", "weights_digest"]

FORMAT = "graspenvs-diffusion-grasp-model"
VERSION = 1
DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "diffusion_v1.pt"
REGENERATE_HINT = ("regenerate it with `python -m grasp_models.diffusion.data_gen --out data/diffusion` then "
                   "`python -m grasp_models.diffusion.train --data data/diffusion --out <checkpoint>`, "
                   "or restore the shipped file with `git checkout grasp_models/checkpoints/diffusion_v1.pt`")


WHAT = "diffusion grasp checkpoint"


def save_checkpoint(path: str | Path, model: DiffusionGraspModel, meta: dict[str, Any] | None = None) -> str:
    """Write ``model`` to ``path``; returns the weights digest."""
    return write_checkpoint(path, FORMAT, VERSION, model.config, model, meta)


def load_checkpoint(path: str | Path | None = None) -> tuple[DiffusionGraspModel, dict[str, Any]]:
    """Load a checkpoint (default: the shipped ``diffusion_v1.pt``) → (model in eval mode, meta).

    Raises (see :func:`grasp_models.checkpoint_file.read_checkpoint`):
        FileNotFoundError: no file at ``path``.
        RuntimeError: the file is not a readable torch file (truncated / corrupt), or its weights do not
            match the stored hash.
        ValueError: a readable file that is not a diffusion-grasp checkpoint of this format version, or
            whose weights do not fit its config.
    """
    path = Path(DEFAULT_CHECKPOINT if path is None else path)
    return load_module(path, FORMAT, VERSION, WHAT, REGENERATE_HINT, DiffusionGraspModel)
