"""Checkpoint file of the alignment policy (format: :mod:`grasp_models.checkpoint_file`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from grasp_models.checkpoint_file import load_weights, read_checkpoint, write_checkpoint
from grasp_models.language.grounding import TEXT_FEATURES
from policies.alignment.model import AlignmentNet

FORMAT = "graspenvs-alignment-policy"
VERSION = 1
WHAT = "policy checkpoint of the A²-style alignment network"
DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "alignment_v1.pt"
# Mixed into ``a2``'s place decisions (mean log-probability with DEFAULT_CHECKPOINT): the same network
# trained from scratch on the original data plus behaviour-cloning data from pick-n-place episodes with
# real grasps (docs/models.md, "Place decisions of two networks").
PLACE_CHECKPOINT = DEFAULT_CHECKPOINT.with_name("alignment_place_v2.pt")
REGENERATE_HINT = ("regenerate it with `python -m policies.alignment.data --task pick` and `--task place` (the "
                   "place network also `--task pickplace`; docs/models.md), then `python -m policies.alignment.train "
                   "--out <checkpoint>`, or restore the shipped files with `git checkout policies/checkpoints/`")


def save_checkpoint(path: str | Path, net: AlignmentNet, config: dict[str, Any], meta: dict[str, Any] | None = None) -> str:
    """Write ``net`` and its ``config`` (``dim``, ``heads``, ``neighbours``, ``num_points``); returns the digest."""
    return write_checkpoint(path, FORMAT, VERSION, dict(config), net, meta)


def load_checkpoint(path: str | Path | None = None) -> tuple[AlignmentNet, dict[str, Any], dict[str, Any]]:
    """→ (network in eval mode, config, meta); errors as :func:`grasp_models.checkpoint_file.read_checkpoint`."""
    path = Path(DEFAULT_CHECKPOINT if path is None else path)
    payload = read_checkpoint(path, FORMAT, VERSION, WHAT, REGENERATE_HINT)
    cfg = dict(payload["config"])
    if cfg.get("text_features") != TEXT_FEATURES:
        raise ValueError(f"{WHAT} {path} was trained on other text inputs ({cfg.get('text_features', 'hashed n-grams')!r}, "
                         f"this code feeds {TEXT_FEATURES!r}); {REGENERATE_HINT}")
    try:
        net = AlignmentNet(int(cfg["dim"]), int(cfg["heads"]), int(cfg["neighbours"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{WHAT} {path}: unusable config {cfg!r} ({exc}); {REGENERATE_HINT}") from exc
    load_weights(net, payload, path, WHAT, REGENERATE_HINT)
    net.eval()
    return net, cfg, dict(payload.get("meta", {}))
