"""Asking a proposer for the current phase's proposals, and the fixed-size arrays that describe them.

One place for what the rollout loop (:mod:`eval.rollout`), the ``Discrete(K)`` wrapper
(:mod:`graspenvs.proposal_wrapper`) and the learned policies (:mod:`policies.alignment`) share:

* :func:`propose_for_phase` — grasp proposals in a grasp phase (only from points inside
  ``info["grasp_region"]`` when the task states one), place candidates in a place phase (only for
  the objects of ``info["place_region"]`` when the task states one: the place proposer gets the
  whole cloud and the region, since objects just outside the zone still block spots at its edge),
  and only those whose position the env's action space accepts.
* :func:`phase_region` — the zone the task states for its next step (None: the whole table).
* :func:`proposal_features` — a proposal set as a (K, :data:`PROPOSAL_DIM`) float32 array.
* :func:`sample_scene_points` — a fixed number of valid cloud points with colours.

A proposer is any object with ``propose(points, segmentation=, rng=, colors=[, held_index=])``
returning a :class:`~graspenvs.grasp_set.GraspSet` (:class:`GraspProposer`; ``grasp_models.registry``
builds them). A grasp proposer with a true ``uses_instruction`` attribute (a language-conditioned one)
also gets ``instruction=``: the clause of ``info["instruction"]`` for the grasp phase.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from graspenvs.grasp_set import GraspSet
from graspenvs.language import instruction_for_phase
from graspenvs.place_set import PLACE_KINDS
from graspenvs.table import OBJECT_MIN_Z

# Proposal feature layout (world frame, m): x, y, z, qw, qx, qy, qz, width, score,
# then one-hot of what the proposal is: grasp, place "in", place "near", place "free".
PROPOSAL_FIELDS = ("x", "y", "z", "qw", "qx", "qy", "qz", "width", "score",
                   "is_grasp", "is_place_in", "is_place_near", "is_place_free")
PROPOSAL_DIM = len(PROPOSAL_FIELDS)
SCORE_CLIP = 10.0  # proposer scores are clipped to ±this in the features (scales are the proposer's own)
FEATURE_LIMIT = 10.0  # bound of every proposal / point feature (m for positions; scores are clipped)


@runtime_checkable
class GraspProposer(Protocol):
    """What the rollout, the ``Discrete(K)`` wrapper and the policies ask of a grasp proposer.

    ``propose`` gets the valid cloud of the current observation — ``points`` (N, 3) world frame, metres,
    table top at z = 0, table points included; ``segmentation`` (N,) object index per point (−1: not an
    object) or None; ``rng`` the episode's generator (use it for every random draw, so a seed gives the
    same grasps); ``colors`` (N, 3) uint8 RGB — and returns a :class:`~graspenvs.grasp_set.GraspSet`:
    TCP positions at closure (world, m), rotations (+z approach, +y closing), widths = the opening the
    grasp needs, metres (≤ 0.08; the gripper opens 2 cm wider for the approach; 0 = fully open), scores (higher = better;
    any scale, ``top_score`` and the features read them as given), ``object_ids`` (segmentation
    index each grasp is meant for, −1 unknown: the rollout then attributes it from the segmentation).
    Grasps whose position lies outside the env's action box are dropped before the policy sees them
    and counted in the episode record (``outside_action_space``).
    """

    def propose(self, points: np.ndarray, segmentation: np.ndarray | None = None,
                rng: np.random.Generator | None = None, colors: np.ndarray | None = None) -> GraspSet: ...


def within_action_space(proposals: GraspSet, space: gym.spaces.Box) -> GraspSet:
    """Drop proposals whose position lies outside the env's action bounds (the env would refuse them)."""
    lo, hi = space.low[:3], space.high[:3]
    inside = np.all((proposals.positions >= lo) & (proposals.positions <= hi), axis=1)
    return proposals if inside.all() else proposals[np.flatnonzero(inside)]


def in_region(points: np.ndarray, region) -> np.ndarray:
    """Mask of points inside an (x_min, y_min, x_max, y_max) region (m, world)."""
    x0, y0, x1, y1 = region
    return (points[:, 0] >= x0) & (points[:, 0] <= x1) & (points[:, 1] >= y0) & (points[:, 1] <= y1)


def phase_region(info: dict[str, Any]) -> list[float] | None:
    """The (x_min, y_min, x_max, y_max) region (m, world) the task states for its next step: the grasp
    zone in a grasp phase (``info["grasp_region"]``), the place zone in a place phase
    (``info["place_region"]``); None when it states none (the whole table)."""
    return info.get("place_region" if info.get("phase", "grasp") == "place" else "grasp_region")


def propose_for_phase(obs: dict[str, Any], info: dict[str, Any], grasp_proposer, place_proposer,
                      rng: np.random.Generator, action_space: gym.spaces.Box,
                      counts: dict[str, int] | None = None) -> GraspSet:
    """The proposals for the phase ``info["phase"]`` names ("grasp" when absent).

    ``counts`` (optional) receives ``proposed`` (what the proposer returned) and
    ``outside_action_space`` (how many of those were dropped because the env would refuse them).

    Raises:
        ValueError: a place phase and no ``place_proposer``.
    """
    valid = obs["valid"] > 0
    extra: dict[str, Any] = {}
    if info.get("phase", "grasp") == "place":
        if place_proposer is None:
            raise ValueError("this task has a place phase: give a place proposer "
                             "(grasp_models.registry.make_place_proposer())")
        active, extra["held_index"] = place_proposer, int(info["held_index"])
        region = info.get("place_region")
        if region is not None:  # the proposer makes candidates for the zone's objects (whole cloud: obstacles)
            extra["region"] = region
    else:
        active = grasp_proposer
        if getattr(active, "uses_instruction", False):
            extra["instruction"] = instruction_for_phase(str(info["instruction"]), "grasp")
        if info.get("grasp_region") is not None:
            valid &= in_region(obs["points"], info["grasp_region"])
    proposals = active.propose(
        obs["points"][valid],
        segmentation=obs["segmentation"][valid] if "segmentation" in obs else None,
        rng=rng, colors=obs["rgb"][valid], **extra)
    kept = within_action_space(proposals, action_space)
    if counts is not None:
        counts.update(proposed=len(proposals), outside_action_space=len(proposals) - len(kept))
    return kept


def proposal_features(proposals: GraspSet) -> np.ndarray:
    """(K, PROPOSAL_DIM) float32 rows in the :data:`PROPOSAL_FIELDS` layout.

    A :class:`~graspenvs.place_set.PlaceSet` (it has ``kinds``) sets the place one-hots, any other
    GraspSet ``is_grasp``.
    """
    k = len(proposals)
    out = np.zeros((k, PROPOSAL_DIM), dtype=np.float32)
    out[:, 0:3] = proposals.positions
    out[:, 3:7] = proposals.quats_wxyz
    out[:, 7] = proposals.widths
    out[:, 8] = np.clip(np.nan_to_num(proposals.scores), -SCORE_CLIP, SCORE_CLIP)
    kinds = getattr(proposals, "kinds", None)
    if kinds is None:
        out[:, 9] = 1.0
    else:
        for j, kind in enumerate(PLACE_KINDS):
            out[:, 10 + j] = kinds == kind
    return out


def object_point_indices(obs: dict[str, Any], min_z: float = OBJECT_MIN_Z) -> np.ndarray:
    """Indices of the observation's valid cloud points higher than ``min_z`` (m; default: above the
    table top, i.e. on objects — or the robot)."""
    return np.flatnonzero((np.asarray(obs["valid"]) > 0) & (obs["points"][:, 2] > min_z))


def sample_scene_points(obs: dict[str, Any], num_points: int, rng: np.random.Generator,
                        min_z: float = OBJECT_MIN_Z, region=None) -> tuple[np.ndarray, np.ndarray]:
    """``num_points`` valid cloud points higher than ``min_z`` (m; default: above the table top, so
    the points lie on objects — the table is 80–90 % of the cloud) as (num_points, 6) float32
    [x, y, z (m, world), r, g, b (0–1)] and a (num_points,) float32 mask (0 on zero-filled rows when
    the cloud has fewer such points). ``region`` (x_min, y_min, x_max, y_max), m: only points inside it
    (e.g. :func:`phase_region`: the zone the next step acts in).

    Sampled without replacement with ``rng`` (the same rng state gives the same points).
    """
    idx = object_point_indices(obs, min_z)
    if region is not None:
        idx = idx[in_region(obs["points"][idx], region)]
    out = np.zeros((num_points, 6), dtype=np.float32)
    mask = np.zeros(num_points, dtype=np.float32)
    if len(idx) == 0:
        return out, mask
    take = rng.choice(idx, size=min(num_points, len(idx)), replace=False)
    n = len(take)
    out[:n, :3] = obs["points"][take]
    out[:n, 3:] = obs["rgb"][take].astype(np.float32) / 255.0
    mask[:n] = 1.0
    return out, mask


def top_scored(proposals: GraspSet, k: int) -> GraspSet:
    """The ``k`` best-scored proposals, best first (stable on ties, so the order is deterministic)."""
    order = np.argsort(-np.nan_to_num(proposals.scores, nan=-np.inf), kind="stable")[:k]
    return proposals[order]
