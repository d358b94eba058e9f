"""Where the object in the hand is: its pose estimated from the cameras, for the place primitive.

A place aims the **object**, not the hand (:mod:`graspenvs.place_primitive`), so it needs the held
object's centre and lowest point relative to the TCP — which a real grasp leaves offset and tilted,
and which a carry can swing. Two sources (``held_pose=`` of the tasks; docs/protocol.md):

* ``"camera"`` (default): what the robot sees. The object's points in the last observation before the
  grasp that lifted it (the *model*: it stood on the table, seen from above and the sides; the points
  come from the observation's segmentation, as the place candidates' do) are registered to its points
  in a camera capture now (trimmed point-to-point ICP, started from the hand's motion since the grasp,
  rotations by Kabsch through :meth:`scipy.spatial.transform.Rotation.align_vectors`). The estimate is
  the bounding-box centre and the lowest point of the registered model together with the points seen
  now (each a part of the object's surface), and the registration's rotation. With no model, the
  bounding box of the points seen now; with too few points seen now, the model carried rigidly by
  the hand.
* ``"privileged"``: the simulator's collision vertices of the held object (an upper bound to compare
  against; reported apart).

World frame, metres; rotations are 3×3 matrices in the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

HELD_POSE_SOURCES = ("camera", "privileged")
MIN_POINTS = 15          # in-hand points needed to register (fewer: the model carried rigidly)
ICP_ITERATIONS = 30
ICP_MAX_PAIR = 0.02      # m: pairs farther apart are left out of a step (partial overlap, other objects)
ICP_TOLERANCE = 1e-5     # m: stop when the mean pair distance changes less than this
BOTTOM_QUANTILE = 0.01   # lowest point = this quantile of the heights (one stray pixel does not count)


@dataclass(frozen=True)
class HeldPose:
    """The held object's estimated pose: bounding-box ``centre`` (3,), ``bottom`` (z of its lowest point),
    ``rotation`` (3×3: how it turned since the model was taken; identity without a model), ``points``
    seen in the hand, ``source`` (one of :data:`HELD_POSE_SOURCES`, or ``"camera:rigid"`` /
    ``"camera:bbox"`` when the registration could not run) and ``cloud`` (K, 3): the points the
    estimate is made of (registered model and points seen now; the collision vertices for
    ``"privileged"``), world frame, where the object's surface is believed to be now."""

    centre: np.ndarray
    bottom: float
    rotation: np.ndarray
    points: int
    source: str
    cloud: np.ndarray | None = None


def _bbox_centre(p: np.ndarray) -> np.ndarray:
    return 0.5 * (p.min(axis=0) + p.max(axis=0))


def _bottom(p: np.ndarray) -> float:
    return float(np.quantile(p[:, 2], BOTTOM_QUANTILE))


def register(model: np.ndarray, scene: np.ndarray, rotation: np.ndarray, translation: np.ndarray,
             iterations: int = ICP_ITERATIONS, max_pair: float = ICP_MAX_PAIR) -> tuple[np.ndarray, np.ndarray, float]:
    """Rigid ``(R, t)`` with ``R @ model + t`` ≈ ``scene`` (trimmed point-to-point ICP from the given
    start), and the final mean distance of the kept pairs (m). ``model`` (M, 3), ``scene`` (N, 3)."""
    tree = cKDTree(scene)
    R, t = np.asarray(rotation, float), np.asarray(translation, float)
    last = np.inf
    mean = np.inf
    for _ in range(iterations):
        moved = model @ R.T + t
        dist, idx = tree.query(moved)
        keep = dist < max_pair
        if keep.sum() < 3:
            break
        src, dst = moved[keep], scene[idx[keep]]
        cs, cd = src.mean(axis=0), dst.mean(axis=0)
        step, _ = Rotation.align_vectors(dst - cd, src - cs)
        dR = step.as_matrix()
        R, t = dR @ R, dR @ (t - cs) + cd
        mean = float(dist[keep].mean())
        if abs(last - mean) < ICP_TOLERANCE:
            break
        last = mean
    return R, t, mean


def estimate_held_pose(in_hand: np.ndarray, model: np.ndarray | None, hand_motion: tuple[np.ndarray, np.ndarray]
                       ) -> HeldPose:
    """The ``"camera"`` estimate (module doc) from the held object's points seen now (``in_hand``, (N, 3))
    and, if known, its ``model`` points (M, 3) from before the grasp; ``hand_motion`` = (R, t) of the
    TCP from the grasp to now, so that ``R @ p + t`` carries a point rigidly with the hand.

    Raises:
        ValueError: neither a model nor any in-hand point.
    """
    in_hand = np.asarray(in_hand, float).reshape(-1, 3)
    R0, t0 = (np.asarray(x, float) for x in hand_motion)
    if model is None or len(model) == 0:
        if len(in_hand) == 0:
            raise ValueError("the held object is not visible and no model of it was seen before the grasp")
        return HeldPose(_bbox_centre(in_hand), _bottom(in_hand), np.eye(3), len(in_hand), "camera:bbox", in_hand)
    model = np.asarray(model, float).reshape(-1, 3)
    if len(in_hand) < MIN_POINTS:
        R, t, source = R0, t0, "camera:rigid"
    else:
        R, t, _ = register(model, in_hand, R0, t0)
        source = "camera"
    # both clouds are parts of the object's surface once registered: their union bounds it best
    seen = np.concatenate([model @ R.T + t, in_hand])
    return HeldPose(_bbox_centre(seen), _bottom(seen), R, len(in_hand), source, seen)


def privileged_held_pose(vertices: np.ndarray) -> HeldPose:
    """The ``"privileged"`` pose from the simulator's world-frame collision vertices of the held object."""
    v = np.asarray(vertices, float)
    return HeldPose(_bbox_centre(v), float(v[:, 2].min()), np.eye(3), 0, "privileged", v)
