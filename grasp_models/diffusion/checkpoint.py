"""Checkpoint file format of the diffusion grasp model: format tag + version + config + weights + hash.

A file is a ``torch.save`` dict with ``format`` (``FORMAT``), ``version`` (``VERSION``), ``config`` (the
model config dict), ``state_dict``, ``sha256`` (of the weights, see :func:`weights_digest`) and ``meta``
(training summary). :func:`load_checkpoint` refuses anything else with an error that says how to regenerate.
"""

from __future__ import annotations

from pathlib import Path

from grasp_models.checkpoint_file import CheckpointKind, weights_digest
from grasp_models.diffusion.model import DiffusionGraspModel

__all__ = ["DEFAULT_CHECKPOINT", "DIFFUSION", "LANG_CHECKPOINT", "V1_CHECKPOINT", "VERSION", "load_checkpoint", "save_checkpoint", "weights_digest"]

FORMAT = "graspenvs-diffusion-grasp-model"
VERSION = 1
#: diffusion_v1 fine-tuned on seen-object piles plus piles of procedurally randomised training shapes
#: (``bash scripts/train_v2_models.sh``; docs/models.md)
DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "diffusion_v2.pt"
#: the first model, trained on seen-object piles only (its ablation, and the base of diffusion-lang)
V1_CHECKPOINT = DEFAULT_CHECKPOINT.with_name("diffusion_v1.pt")
#: the language-conditioned model (fine-tuned from diffusion_v1; registry name ``diffusion-lang``)
LANG_CHECKPOINT = DEFAULT_CHECKPOINT.with_name("diffusion_lang_v1.pt")
DIFFUSION = CheckpointKind(
    FORMAT, VERSION, DEFAULT_CHECKPOINT, "diffusion grasp checkpoint",
    "regenerate it with `bash scripts/train_v2_models.sh` (diffusion_v2) or `python -m "
    "grasp_models.diffusion.data_gen --out data/diffusion` then `python -m grasp_models.diffusion.train "
    "--data data/diffusion --out <checkpoint>`, or restore the shipped files with "
    "`git checkout grasp_models/checkpoints/`",
    DiffusionGraspModel)
#: (path, model, meta=None) -> weights digest
save_checkpoint = DIFFUSION.save
#: (path=None) -> (model in eval mode, meta). Raises FileNotFoundError (no file), RuntimeError (not a
#: readable torch file, or weights that do not match the stored hash), ValueError (another format or
#: format version, or weights that do not fit the config) — each naming the file and the fix.
load_checkpoint = DIFFUSION.load
