"""Box model of the Franka Panda hand in the TCP frame, for point-cloud collision checks.

Frame: ManiSkill's ``panda_hand_tcp`` (see :mod:`graspenvs.grasp_set`): +z approach (palm → fingertips),
+y closing axis, x = y × z, origin midway between the finger pads at closure.

Every number below was measured from the ManiSkill 3.0.1 assets
(``mani_skill/assets/robots/panda/panda_v2.urdf`` and ``franka_description/meshes/collision/*.stl``):

* ``panda_hand_tcp_joint``: TCP = hand origin + 0.1034 m along hand +z.
* ``panda_finger_joint{1,2}``: finger origins at hand z = 0.0584 m, i.e. TCP z = -0.0450 m; each finger
  slides ±y by half the opening, so a finger's inner (pad) face lies at |y| = width / 2.
* ``hand.stl`` bounds (hand frame): x ∈ [-0.0316, 0.0316], y ∈ [-0.1040, 0.1004], z ∈ [-0.0259, 0.0660];
  above hand z = 0.02 the body narrows to |x| ≤ 0.0221 (slice bounds of the same mesh).
* finger collision boxes (urdf, finger frame): rubber tip centre (0, 7.58e-3, 45.25e-3) size
  (17.5e-3, 15.2e-3, 18.5e-3); diagonal / screw mount / sledge boxes together span x ∈ ±0.011,
  y ∈ [0.0024, 0.0260], z ∈ [0.0003, 0.0403].
* wrist (``link7.stl``, 0.107 m behind the hand along -z, rotated 45° about z): its hull spans
  link7 z ∈ [0.052, 0.107], x, y ∈ [-0.044, 0.081]; rotated into the hand frame that is
  x ∈ ±0.0884, y ∈ [-0.062, 0.115]. Used as a conservative box (optional).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspenvs.grasp_set import PANDA_MAX_WIDTH

TCP_OFFSET_FROM_HAND = 0.1034  # m, panda_hand → panda_hand_tcp along +z (urdf)
FINGER_ORIGIN_Z = 0.0584 - TCP_OFFSET_FROM_HAND  # -0.0450 m, finger frame origin in TCP z

# Palm / hand body (hand.stl), TCP frame.
HAND_Z_MIN = -0.0259 - TCP_OFFSET_FROM_HAND  # -0.1293 m (back of the hand, flange side)
HAND_Z_MAX = 0.0660 - TCP_OFFSET_FROM_HAND  # -0.0374 m (palm face the fingers stick out of)
HAND_Z_SPLIT = 0.0200 - TCP_OFFSET_FROM_HAND  # -0.0834 m, where the body widens in x
HAND_HALF_Y = 0.1040  # m (mesh: -0.1040 … 0.1004, taken symmetric)
PALM_HALF_X = 0.0221  # m, hand z ∈ [0.02, 0.066]
BASE_HALF_X = 0.0316  # m, hand z ∈ [-0.026, 0.02]

# Finger pad (rubber tip box), TCP frame; y measured outward from the pad face at |y| = width/2.
PAD_HALF_X = 0.0175 / 2
PAD_Y_IN, PAD_Y_OUT = 0.0, 0.0152
PAD_Z_MIN = FINGER_ORIGIN_Z + 0.04525 - 0.0185 / 2  # -0.0090 m
PAD_Z_MAX = FINGER_ORIGIN_Z + 0.04525 + 0.0185 / 2  # +0.0095 m (fingertip)
PAD_LENGTH = PAD_Z_MAX - PAD_Z_MIN  # 0.0185 m

# Finger body (diagonal + screw mount + sledge boxes' hull), TCP frame, y outward from the pad face.
FINGER_BODY_HALF_X = 0.0110
FINGER_BODY_Y_IN, FINGER_BODY_Y_OUT = 0.0024, 0.0260
FINGER_BODY_Z_MIN = FINGER_ORIGIN_Z + 0.0003  # -0.0447 m
FINGER_BODY_Z_MAX = FINGER_ORIGIN_Z + 0.0403  # -0.0047 m

# Wrist (link7 hull), TCP frame.
WRIST_HALF_X = 0.0884
WRIST_Y_MIN, WRIST_Y_MAX = -0.062, 0.115
WRIST_Z_MIN = -TCP_OFFSET_FROM_HAND - (0.107 - 0.052)  # -0.1584 m
WRIST_Z_MAX = -TCP_OFFSET_FROM_HAND  # -0.1034 m


@dataclass(frozen=True)
class HandBox:
    """Axis-aligned box in the TCP frame.

    If ``finger`` is True, ``y_lo``/``y_hi`` are offsets outward from the pad face (|y| = width/2) and
    the box is mirrored onto both fingers; otherwise they are absolute TCP-frame y bounds.
    """

    name: str
    half_x: float
    y_lo: float
    y_hi: float
    z_lo: float
    z_hi: float
    finger: bool = False


class PandaHandModel:
    """Collision boxes of the Panda hand, width-dependent fingers, and the closing region.

    Args:
        include_wrist: also treat the link7 hull behind the hand as an obstacle-free requirement.
        padding: metres added on every side of every box (a safety margin for noisy clouds), except the
            fingers' inner faces: the grasped object's own surface lies just inside the closing region
            and must not count as a collision (the opening margin of the grasp is its clearance).
    """

    def __init__(self, include_wrist: bool = True, padding: float = 0.0) -> None:
        p = float(padding)
        boxes = [
            HandBox("palm", PALM_HALF_X + p, -HAND_HALF_Y - p, HAND_HALF_Y + p, HAND_Z_SPLIT - p,
                    HAND_Z_MAX + p),
            HandBox("hand_base", BASE_HALF_X + p, -HAND_HALF_Y - p, HAND_HALF_Y + p, HAND_Z_MIN - p,
                    HAND_Z_SPLIT + p),
            HandBox("finger_pad", PAD_HALF_X + p, PAD_Y_IN, PAD_Y_OUT + p, PAD_Z_MIN - p, PAD_Z_MAX + p,
                    finger=True),
            HandBox("finger_body", FINGER_BODY_HALF_X + p, FINGER_BODY_Y_IN, FINGER_BODY_Y_OUT + p,
                    FINGER_BODY_Z_MIN - p, FINGER_BODY_Z_MAX + p, finger=True),
        ]
        if include_wrist:
            boxes.append(HandBox("wrist", WRIST_HALF_X + p, WRIST_Y_MIN - p, WRIST_Y_MAX + p, WRIST_Z_MIN - p,
                                 WRIST_Z_MAX + p))
        self.boxes: tuple[HandBox, ...] = tuple(boxes)
        self.padding = p

    # ------------------------------------------------------------------ geometry queries
    @property
    def max_half_y(self) -> float:
        """Largest |y| reached by a fixed (non-finger) box."""
        return max(max(abs(b.y_lo), abs(b.y_hi)) for b in self.boxes if not b.finger)

    def bounding_radius_xz(self) -> float:
        """Radius in the TCP x–z plane that contains every box (fingers included)."""
        return max(float(np.hypot(b.half_x, max(abs(b.z_lo), abs(b.z_hi)))) for b in self.boxes)

    def collision_mask(self, local: np.ndarray, widths: np.ndarray | float) -> np.ndarray:
        """Boolean (M,): which TCP-frame points (M, 3) lie inside any hand box.

        ``widths`` is a scalar or (M,) per-point opening (the width of the grasp each point belongs to).
        Points strictly between the fingers (|y| < width/2) are never inside a finger box.
        """
        local = np.asarray(local, dtype=np.float64).reshape(-1, 3)
        return self.hits(local[:, 0], local[:, 1], local[:, 2], np.broadcast_to(widths, local[:, 0].shape))

    def hits(self, x: np.ndarray, y: np.ndarray, z: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Mask of points inside any hand box, from their TCP-frame coordinates as separate arrays
        (x, y, z in metres, each (P,)) and the opening ``w`` of each point's grasp (P,): the per-pair
        form the proposers' vectorised collision tests call on (grasp, point) pairs."""
        return HandPairs(self, x, y, w).hits(z)

    @staticmethod
    def closing_region_mask(local: np.ndarray, widths: np.ndarray | float) -> np.ndarray:
        """Boolean (M,): TCP-frame points between the two finger pads (the volume the pads sweep)."""
        local = np.asarray(local, dtype=np.float64).reshape(-1, 3)
        return between_pads(local[:, 0], local[:, 1], local[:, 2], np.broadcast_to(widths, local[:, 0].shape))

    def near_mask(self, lx: np.ndarray, ly: np.ndarray, lz: np.ndarray, y_shift: float = 0.0,
                  z_back: float = 0.0) -> np.ndarray:
        """Mask of TCP-frame points (coordinate arrays of any matching shape, float32) that may lie in a
        hand box or the closing region at any opening ≤ ``PANDA_MAX_WIDTH``, with the jaw re-centred by
        up to ``y_shift`` m along ±y and the TCP moved back by up to ``z_back`` m along its approach.

        The union of two boxes (plus 0.1 mm): the finger region (|x| up to the widest finger box or pad,
        the fingers' z span) and the body region (hand and wrist, |x| up to the wrist, behind the
        fingers). A superset of every finer test; in clutter it holds about a third of the pairs of the
        single box around the whole hand, whose width the wrist sets at every height.
        """
        fingers = [b for b in self.boxes if b.finger]
        body = [b for b in self.boxes if not b.finger]
        y = max(max(abs(b.y_lo), abs(b.y_hi)) + (0.5 * PANDA_MAX_WIDTH if b.finger else 0.0) for b in self.boxes)
        y = np.float32(y + y_shift + 1e-4)
        xf = np.float32(max([b.half_x for b in fingers] + [PAD_HALF_X]) + 1e-4)
        zf_lo = np.float32(min([b.z_lo for b in fingers] + [PAD_Z_MIN]) - z_back - 1e-4)
        zf_hi = np.float32(max([b.z_hi for b in fingers] + [PAD_Z_MAX]) + 1e-4)
        ax = np.abs(lx)
        near = (ax <= xf) & (lz >= zf_lo) & (lz <= zf_hi)
        if body:
            xb = np.float32(max(b.half_x for b in body) + 1e-4)
            zb_lo = np.float32(min(b.z_lo for b in body) - z_back - 1e-4)
            zb_hi = np.float32(max(b.z_hi for b in body) + 1e-4)
            near |= (ax <= xb) & (lz >= zb_lo) & (lz <= zb_hi)
        return near & (np.abs(ly) <= y)

    def min_world_z(self, positions: np.ndarray, rotations: np.ndarray, widths: np.ndarray) -> np.ndarray:
        """(K,) lowest world z reached by any hand box for grasps (K,3) positions, (K,3,3) rotations."""
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
        widths = np.asarray(widths, dtype=np.float64).reshape(-1)
        rz = rotations[:, 2, :]  # world-z row: z_world = pos_z + rz · local
        out = np.full(len(positions), np.inf)
        for b in self.boxes:
            zc, hz = 0.5 * (b.z_lo + b.z_hi), 0.5 * (b.z_hi - b.z_lo)
            hy = 0.5 * (b.y_hi - b.y_lo)
            if b.finger:
                centres_y = [0.5 * widths + 0.5 * (b.y_lo + b.y_hi), -(0.5 * widths + 0.5 * (b.y_lo + b.y_hi))]
            else:
                centres_y = [np.full(len(widths), 0.5 * (b.y_lo + b.y_hi))]
            ext = np.abs(rz[:, 0]) * b.half_x + np.abs(rz[:, 1]) * hy + np.abs(rz[:, 2]) * hz
            for cy in centres_y:
                cz = positions[:, 2] + rz[:, 1] * cy + rz[:, 2] * zc
                out = np.minimum(out, cz - ext)
        return out

    def count_collisions(self, points: np.ndarray, positions: np.ndarray, rotations: np.ndarray,
                         widths: np.ndarray) -> np.ndarray:
        """(K,) number of world points (N,3) inside the hand of each grasp. Reference (dense) version."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
        widths = np.asarray(widths, dtype=np.float64).reshape(-1)
        out = np.zeros(len(positions), dtype=np.int64)
        for k in range(len(positions)):
            local = (points - positions[k]) @ rotations[k]
            out[k] = int(self.collision_mask(local, widths[k]).sum())
        return out


class HandPairs:
    """(grasp, point) pairs tested against the hand boxes, x and y once, z per query.

    A grasp moved along its approach axis changes only the pairs' local z (a retreat by d raises every
    point's z by d), so the depth refinement of a proposer tests the same x / y at several z:
    :meth:`hits` repeats only the z comparisons. ``x``, ``y`` (P,) TCP-frame metres, ``w`` (P,) the
    opening of each pair's grasp.
    """

    def __init__(self, hand: PandaHandModel, x: np.ndarray, y: np.ndarray, w: np.ndarray) -> None:
        ax = np.abs(x)
        ay_rel = np.abs(y) - 0.5 * w  # offset outward from the pad face
        self._parts = []
        for b in hand.boxes:
            yy = ay_rel if b.finger else y
            self._parts.append(((ax <= b.half_x) & (yy >= b.y_lo) & (yy <= b.y_hi), b.z_lo, b.z_hi))
        self._shape = np.shape(x)

    def hits(self, z: np.ndarray) -> np.ndarray:
        """Mask (P,) of the pairs inside any hand box at TCP-frame heights ``z`` (P,)."""
        hit = np.zeros(self._shape, dtype=bool)
        for xy, lo, hi in self._parts:
            hit |= xy & (z >= lo) & (z <= hi)
        return hit


def between_pads(x: np.ndarray, y: np.ndarray, z: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """Which TCP-frame points (coordinate arrays, any matching shape) lie between the finger pads of a
    grasp opened to ``widths`` (broadcast against them)."""
    return (np.abs(x) <= PAD_HALF_X) & (np.abs(y) < 0.5 * widths) & (z >= PAD_Z_MIN) & (z <= PAD_Z_MAX)


def local_planes(points_t: np.ndarray, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """TCP-frame coordinates of N points under c grasps as (3, c, N) float32 planes (x, y, z), candidate-major.

    ``points_t``: (3, N) float32 world points (transposed, contiguous); ``pos`` (c, 3), ``rot`` (c, 3, 3) with
    local = (p − pos) R. One GEMM; contiguous planes keep the element-wise tests fast.
    """
    R = rot.astype(np.float32)
    c = len(R)
    planes = (R.transpose(2, 0, 1).reshape(3 * c, 3) @ points_t).reshape(3, c, points_t.shape[1])
    planes -= np.einsum("cj,cjk->kc", pos.astype(np.float32), R)[:, :, None]
    return planes
