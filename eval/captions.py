"""What the episode observers (rerun recordings, videos) write about an episode: the scene objects'
labels, how one attempt went, and the artefact file names.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym

__all__ = ["Outcome", "artefact_path", "describe_attempt", "object_labels"]

#: how one primitive went: the goal reached, something else happened (e.g. a non-target lifted), nothing
Outcome = Literal["success", "partial", "failure"]


def artefact_path(directory: str | Path, key: str, suffix: str) -> Path:
    """``directory/<key as a file name><suffix>``: ``/`` becomes ``__``, other unsafe characters ``_``.

    ``"pick_seen_03/run07"`` → ``pick_seen_03__run07.rrd``.
    """
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", key.replace("/", "__")).strip(".") or "episode"
    return Path(directory) / f"{stem}{suffix}"


def object_labels(env: gym.Env, info: Mapping[str, Any]) -> list[str]:
    """Catalogue labels of the scene objects (``info["object_ids"]``); the id where none is known."""
    catalogue = getattr(env.unwrapped, "catalogue", None)
    labels = []
    for obj_id in info.get("object_ids", []):
        try:
            labels.append(catalogue.get(obj_id).label if catalogue is not None else str(obj_id))
        except KeyError:
            labels.append(str(obj_id))
    return labels


def describe_attempt(info: Mapping[str, Any], labels: Sequence[str]) -> tuple[Outcome, str]:
    """How the primitive just executed went, from the env's ``info``: an outcome and a short phrase,
    e.g. ``("partial", "lifted 5: yellow cup, not a target")``. Steps that are not grasps (no
    ``lifted_object`` in ``info``, e.g. a place) are judged by ``success`` and ``failure_reason``."""
    if "lifted_object" not in info:
        if info.get("success"):
            return "success", "succeeded"
        reason = info.get("failure_reason")
        return ("failure", f"failed: {reason}") if reason else ("partial", "done; goal not reached yet")
    lifted = int(info.get("lifted_object", -1))
    if lifted >= 0:
        name = labels[lifted] if lifted < len(labels) else "?"
        if info.get("lifted_is_target"):
            return "success", f"lifted {lifted}: {name} (a target)"
        return "partial", f"lifted {lifted}: {name}, not a target"
    return "failure", f"failed: {info.get('failure_reason') or 'no object lifted'}"
