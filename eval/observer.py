"""Hooks into the rollout loop for everything that watches an episode without changing it.

:func:`eval.rollout.run_episode` calls an :class:`EpisodeObserver` at reset, after every primitive
(grasp or place) and at the end. Observers write per-episode artefacts (rerun recordings, videos);
they never touch the record that goes to ``episodes.jsonl``.

In worker processes observers are built from plain config (:func:`observer_from_config`), since jobs
are pickled and a recorder holding an open file cannot travel. What the observers write about an
attempt (labels, outcome, file names) is in :mod:`eval.captions`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym

__all__ = ["EpisodeObserver", "ObserverGroup", "observer_from_config"]


@runtime_checkable
class EpisodeObserver(Protocol):
    """What the rollout loop tells an observer. ``spec`` is the :class:`eval.rollout.EpisodeSpec`."""

    def on_reset(self, obs: Mapping[str, Any], info: Mapping[str, Any], spec: Any) -> None:
        """After ``env.reset``: the first observation and info of the episode."""

    def on_step(self, obs_before: Mapping[str, Any], proposals: Any, choice: int, obs_after: Mapping[str, Any],
                info: Mapping[str, Any], attempt_record: Mapping[str, Any]) -> None:
        """After one ``env.step``. ``proposals`` is the pose set the policy chose index ``choice`` from
        (a :class:`~graspenvs.grasp_set.GraspSet` or any set with ``positions`` / ``quats_wxyz`` /
        ``scores``); ``attempt_record`` is the entry just appended to the record's ``attempt_log``."""

    def on_end(self, record: Mapping[str, Any]) -> None:
        """The episode's finished record (see :mod:`eval.records`); close files here."""


class ObserverGroup:
    """Several observers called in order, as one."""

    def __init__(self, observers: Sequence[EpisodeObserver]):
        self.observers = list(observers)

    def on_reset(self, obs, info, spec) -> None:
        for o in self.observers:
            o.on_reset(obs, info, spec)

    def on_step(self, obs_before, proposals, choice, obs_after, info, attempt_record) -> None:
        for o in self.observers:
            o.on_step(obs_before, proposals, choice, obs_after, info, attempt_record)

    def on_end(self, record) -> None:
        for o in self.observers:
            o.on_end(record)


def observer_from_config(cfg: Mapping[str, Any], env: gym.Env) -> EpisodeObserver | None:
    """The observer asked for by ``cfg["record_dir"]`` (rerun) and ``cfg["video_dir"]`` (video), or None.

    A video needs an env made with ``render_mode="rgb_array"``.
    """
    observers: list[EpisodeObserver] = []
    if cfg.get("record_dir"):
        from eval.recording import RerunObserver

        observers.append(RerunObserver(cfg["record_dir"], env))
    if cfg.get("video_dir"):
        from eval.video import VideoObserver

        observers.append(VideoObserver(cfg["video_dir"], env, fps=float(cfg.get("video_fps", 1.0))))
    if not observers:
        return None
    return observers[0] if len(observers) == 1 else ObserverGroup(observers)
