"""Checkpoint file of the grasp evaluator (format tag + version + config + weights + SHA-256 + meta)."""

from __future__ import annotations

from pathlib import Path

from grasp_models.checkpoint_file import CheckpointKind
from grasp_models.evaluator.model import GraspEvaluator

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "evaluator_v2.pt"
#: the evaluator paired with diffusion_v2 (GraspGen's "on-generator" pairing): trained on the composed
#: diffusion pipeline's own samples, with the contact crop and features; the ``diffusion`` composition's
#: default, while ``antipodal+eval`` / ``liegrasp+eval`` / ``diffusion-lang+eval`` keep evaluator_v2
#: (regenerate with ``bash scripts/train_v2_models.sh``)
DIFFUSION_V2_EVALUATOR = DEFAULT_CHECKPOINT.with_name("evaluator_v4.pt")
EVALUATOR = CheckpointKind(
    "graspenvs-grasp-evaluator", 1, DEFAULT_CHECKPOINT, "grasp evaluator checkpoint",
    "regenerate it with `bash scripts/train_evaluator.sh`, or restore the shipped file with "
    "`git checkout grasp_models/checkpoints/evaluator_v2.pt`", GraspEvaluator)
save_evaluator = EVALUATOR.save  # (path, model, meta=None) -> weights digest
load_evaluator = EVALUATOR.load  # (path=None) -> (model in eval mode, meta); clear errors when corrupt
