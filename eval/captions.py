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


def describe_attempt(entry: Mapping[str, Any], labels: Sequence[str]) -> tuple[Outcome, str]:
    """How the primitive just executed went, from its attempt-log entry
    (:class:`eval.records.AttemptEntry`): an outcome and a short phrase, e.g. ``("partial", "lifted 5:
    yellow cup, not a target")``. A place step (``phase`` "place") is judged by ``success`` and
    ``failure_reason``; a grasp step by what it lifted."""
    if entry.get("phase", "grasp") == "place":
        if entry.get("success"):
            return "success", "placed: the relation holds"
        return "failure", f"place failed: {entry.get('failure_reason') or 'relation'}"
    lifted = int(entry.get("lifted_object", -1))
    if lifted >= 0:
        name = labels[lifted] if lifted < len(labels) else "?"
        if entry.get("lifted_is_target"):
            return "success", f"lifted {lifted}: {name} (a target)"
        return "partial", f"lifted {lifted}: {name}, not a target"
    return "failure", f"failed: {entry.get('failure_reason') or 'no object lifted'}"
