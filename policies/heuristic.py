"""Baseline policies: uniform random, highest proposer score, and the privileged oracle."""

from __future__ import annotations

from typing import Any

import numpy as np

from graspenvs.grasp_set import GraspSet


class RandomPolicy:
    """Uniform over the proposals (seeded)."""

    name = "random"
    privileged = False

    def __init__(self, seed: int | None = None):
        self.rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def act(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> int:
        return int(self.rng.integers(len(proposals)))


class TopScorePolicy:
    """The proposal with the highest proposer score (first on ties)."""

    name = "top_score"
    privileged = False

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> int:
        return int(np.argmax(proposals.scores))


class OraclePolicy:
    """Privileged: the best-scored proposal on an acceptable target.

    A proposal's object is the one it was made for (``proposals.object_ids``, which proposers fill
    from the segmentation). If no proposal lies on a target, falls back to the best-scored proposal
    (a wrong object lifted is removed, which may uncover a target) — as an A² oracle would.
    """

    name = "oracle"
    privileged = True

    def reset(self, seed: int | None = None) -> None:
        pass

    def act(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> int:
        targets = np.asarray(info["target_indices"], dtype=np.int64)
        on_target = np.isin(proposals.object_ids, targets)
        scores = np.where(on_target, proposals.scores, -np.inf)
        if not np.any(on_target):
            scores = proposals.scores
        return int(np.argmax(scores))


POLICIES = {"random": RandomPolicy, "top_score": TopScorePolicy, "oracle": OraclePolicy}


def make_policy(name: str, seed: int | None = None):
    """Build a policy by name (``random``, ``top_score``, ``oracle``)."""
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; choose one of {sorted(POLICIES)}")
    return POLICIES[name](seed) if name == "random" else POLICIES[name]()
