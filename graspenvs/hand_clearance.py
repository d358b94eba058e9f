"""Whether the hand and the object it holds, lowered straight down to a release pose, would sweep
through objects the cameras see.

The place primitive aims the held object over its target; the hand around it is wider (the Panda hand
body is 21 cm along its closing axis) and can come down on a tall neighbour — a bottle beside the box
the object goes on, a can beside the spot — which pushes the arm sideways and lets the object go off
target (docs/protocol.md, "place"). :func:`hand_boxes` reads the hand's own collision shapes (hand
body, both fingers as they hold the object now, the wrist link) as boxes in the TCP frame;
:func:`descent_hits` tests a descent against points of the scene. The held object can hit them
too: a mug held off-centre hangs below and beside the fingers, a marker held at an angle reaches
past them, and meeting a neighbour's top on the way down stops the descent and lets the object go
in the air (:func:`held_contact_height`, on the points of the held object's pose estimate).
"""

from __future__ import annotations

import numpy as np
import sapien
from scipy.spatial import cKDTree

from graspenvs.sapien_handles import scene_object

HAND_LINKS = ("panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_link7")
CLEARANCE_MARGIN = 0.01  # m around every box (point-cloud noise, the arm's tracking error)
SWEEP_STEP = 0.01        # m between the tested hand positions along the descent
HELD_VOXEL = 0.005       # m: the held object's points are thinned to one per voxel this size


def _shape_vertices(shape) -> np.ndarray:
    """A collision shape's vertices (or box corners) in its link's frame, m."""
    if isinstance(shape, sapien.physx.PhysxCollisionShapeBox):
        h = np.asarray(shape.half_size, np.float64)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], np.float64) * h
    else:
        corners = np.asarray(shape.get_vertices(), np.float64) * np.asarray(shape.get_scale(), np.float64)
    T = shape.get_local_pose().to_transformation_matrix()
    return corners @ T[:3, :3].T + T[:3, 3]


def hand_boxes(agent) -> list[tuple[np.ndarray, np.ndarray]]:
    """Axis-aligned boxes ``(low, high)`` (m, TCP frame) around each collision shape of the hand, the
    fingers (at their current opening) and the wrist link."""
    tcp = agent.tcp.pose
    T_tcp = sapien.Pose(p=tcp.p[0].numpy(), q=tcp.q[0].numpy()).to_transformation_matrix()
    to_tcp = np.linalg.inv(T_tcp)
    boxes = []
    for link in agent.robot.get_links():
        if link.name not in HAND_LINKS:
            continue
        comp = scene_object(link)
        T = to_tcp @ comp.entity_pose.to_transformation_matrix()
        for shape in comp.get_collision_shapes():
            v = _shape_vertices(shape) @ T[:3, :3].T + T[:3, 3]
            boxes.append((v.min(axis=0), v.max(axis=0)))
    return boxes


def descent_hits(points: np.ndarray, boxes: list[tuple[np.ndarray, np.ndarray]], rotation: np.ndarray,
                 release: np.ndarray, height: float) -> int:
    """How many of ``points`` (N, 3 world, m) the hand's ``boxes`` (TCP frame) pass through while the TCP
    goes straight down from ``height`` m above ``release`` to ``release`` (world, m) with the hand at
    ``rotation`` (3×3, TCP → world), each box grown by ``CLEARANCE_MARGIN``."""
    if len(points) == 0 or not boxes:
        return 0
    low = np.array([b[0] for b in boxes]) - CLEARANCE_MARGIN
    high = np.array([b[1] for b in boxes]) + CLEARANCE_MARGIN
    # a point a box can reach lies within the boxes' farthest corner of the TCP, which moves straight up:
    # horizontally that close to the release point (the others are left out before the sweep)
    reach = float(np.max(np.linalg.norm(np.stack([np.abs(low), np.abs(high)]).max(axis=0), axis=1)))
    points = points[np.linalg.norm(points[:, :2] - release[:2], axis=1) <= reach]
    hit = np.zeros(len(points), bool)
    for s in np.arange(0.0, height + SWEEP_STEP / 2, SWEEP_STEP):
        local = (points - (release + [0.0, 0.0, s])) @ rotation  # (N, 3) in the TCP frame at this height
        inside = np.all((local[:, None, :] >= low) & (local[:, None, :] <= high), axis=2).any(axis=1)
        hit |= inside
    return int(hit.sum())


def held_contact_height(points: np.ndarray, held_local: np.ndarray, rotation: np.ndarray, release: np.ndarray,
                        height: float) -> float | None:
    """The highest TCP offset (m above ``release``, a multiple of ``SWEEP_STEP`` in [0, ``height``]) at
    which the held object — its points ``held_local`` (K, 3, TCP frame) — comes within
    ``CLEARANCE_MARGIN`` (per axis) of one of ``points`` (N, 3 world, m) while the TCP goes straight down
    to ``release`` (world, m) with the hand at ``rotation`` (3×3, TCP → world); None: it never does."""
    if len(points) == 0 or len(held_local) == 0:
        return None
    held = np.asarray(held_local, np.float64)
    keys = np.floor(held / HELD_VOXEL).astype(np.int64)
    held = held[np.unique(keys, axis=0, return_index=True)[1]]
    world = held @ np.asarray(rotation).T                      # offsets from the TCP, world axes
    reach = float(np.linalg.norm(world[:, :2], axis=1).max()) + CLEARANCE_MARGIN
    points = points[np.linalg.norm(points[:, :2] - release[:2], axis=1) <= reach]
    if len(points) == 0:
        return None
    tree = cKDTree(world)
    for s in np.arange(height, -SWEEP_STEP / 2, -SWEEP_STEP):  # from the top: the first hit is the highest
        d, _ = tree.query(points - (release + [0.0, 0.0, s]), p=np.inf, distance_upper_bound=CLEARANCE_MARGIN)
        if np.isfinite(d).any():
            return float(max(s, 0.0))
    return None
