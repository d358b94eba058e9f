"""Checkpoint file of the grasp evaluator (format tag + version + config + weights + SHA-256 + meta)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from grasp_models.checkpoint_file import load_module, write_checkpoint
from grasp_models.evaluator.model import GraspEvaluator

FORMAT = "graspenvs-grasp-evaluator"
VERSION = 1
DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "evaluator_v1.pt"
WHAT = "grasp evaluator checkpoint"
REGENERATE_HINT = ("regenerate it with `bash scripts/train_evaluator.sh`, or restore the shipped file with "
                   "`git checkout grasp_models/checkpoints/evaluator_v1.pt`")


def save_evaluator(path: str | Path, model: GraspEvaluator, meta: dict[str, Any] | None = None) -> str:
    """Write ``model`` to ``path``; returns the weights digest."""
    return write_checkpoint(path, FORMAT, VERSION, model.config, model, meta)


def load_evaluator(path: str | Path | None = None) -> tuple[GraspEvaluator, dict[str, Any]]:
    """Load an evaluator (default: the shipped ``evaluator_v1.pt``) → (model in eval mode, meta).

    Raises FileNotFoundError / RuntimeError (corrupt, hash mismatch) / ValueError (other format, or
    weights that do not fit), each naming the file and how to regenerate it.
    """
    path = Path(DEFAULT_CHECKPOINT if path is None else path)
    return load_module(path, FORMAT, VERSION, WHAT, REGENERATE_HINT, GraspEvaluator)
