"""Checkpoint files of LieGrasPFormer (format tag + version + config + weights + SHA-256 + meta)."""

from __future__ import annotations

from pathlib import Path

from grasp_models.checkpoint_file import CheckpointKind
from grasp_models.liegrasp.model import LieGrasPFormer

CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "checkpoints"
DEFAULT_CHECKPOINT = CHECKPOINT_DIR / "liegrasp_v1.pt"
POINTNET_CHECKPOINT = CHECKPOINT_DIR / "liegrasp_pointnet_v1.pt"  # the ablation without offset-attention
LIEGRASP = CheckpointKind(
    "graspenvs-liegrasp", 1, DEFAULT_CHECKPOINT, "LieGrasPFormer checkpoint",
    "retrain it with `bash scripts/train_liegrasp.sh`, or restore the shipped file with "
    "`git checkout grasp_models/checkpoints/`", LieGrasPFormer)
save_liegrasp = LIEGRASP.save  # (path, model, meta=None) -> weights digest
load_liegrasp = LIEGRASP.load  # (path=None) -> (model in eval mode, meta); clear errors when corrupt
