"""The one interface every grasp-choosing policy implements."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from graspenvs.grasp_set import GraspSet


@runtime_checkable
class GraspPolicy(Protocol):
    """Chooses one of the K proposals for the current observation.

    ``act`` returns an index into ``proposals`` (0 <= index < len(proposals)); it is never called
    with an empty set (the rollout ends the episode with "no_candidate" instead).
    ``info`` is the env's last info dict; only privileged policies may read ``target_indices``.
    """

    name: str
    privileged: bool

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, obs: dict[str, Any], proposals: GraspSet, info: dict[str, Any]) -> int: ...
