"""What the observation cameras render of the robot: only the links that can reach a valid point.

The Panda's visual meshes hold ~127 k triangles (about 50 times the pile's), and the CPU renderer
(lavapipe, docs/platform.md) processes them for each of the three sensor cameras, although most of the
arm lies outside the workspace box whose points the observation keeps (``valid``; outside it the
points are flagged invalid). While the sensor cameras capture, :class:`SensorRobotCulling` hides each
robot link whose bounding box lies, for every camera, outside its view frustum or outside its *sight
hull* -- the convex hull of the camera's optical centre and the workspace box, which holds every ray
from the camera to a point of the box -- and shows it again afterwards. Such a link can neither
appear at a valid pixel nor hide one, and the scenes' lights cast no shadows (ManiSkill's
``enable_shadow`` is off; with shadows on, the env renders every link), so every valid point's
position, colour and segmentation is the same as with the whole robot shown (the test compares the
observations array for array, with the arm parked and with it over the pile). Invalid pixels may
differ (the hidden links are missing from them). The human render camera behind ``render()`` and
videos still see the whole robot, and ``graspenvs-eval --record`` renders the sensors in full (its
camera images show the invalid pixels too). Env kwarg ``sensor_robot="full"`` renders every link for
the sensors.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import sapien
from scipy.spatial import ConvexHull

SENSOR_ROBOT_MODES = ("culled", "full")
CULL_MARGIN = 0.01  # m added to each link's bounding box and to the workspace box: conservative under rounding


def _transform(pose: sapien.Pose) -> np.ndarray:
    """4 × 4 homogeneous matrix of a SAPIEN pose."""
    return np.asarray(pose.to_transformation_matrix(), np.float64)


_BOXES: dict[tuple, tuple[np.ndarray, np.ndarray] | None] = {}  # per process: the robot is rebuilt every scene


def _shapes_key(body: sapien.render.RenderBodyComponent) -> tuple | None:
    """What a body's bounding box depends on — each render shape's mesh file, scale and local pose — or
    None when a shape has no file (built in code: not cached)."""
    key = []
    for s in body.render_shapes:
        name = getattr(s, "filename", None)
        if not name:
            return None
        key.append((name, tuple(np.round(s.scale, 9)), tuple(np.round(np.r_[s.local_pose.p, s.local_pose.q], 9))))
    return tuple(key)


def bounding_box(body: sapien.render.RenderBodyComponent) -> tuple[np.ndarray, np.ndarray] | None:
    """(centre (3,), half-extents (3,)) of the box, axis-aligned in the body's entity frame (metres),
    around all its render-mesh vertices (scaled and placed by each shape's local pose); None for a body
    without triangle meshes. Cached per process by the shapes' mesh files, scales and poses."""
    key = _shapes_key(body)
    if key is None:
        return _vertex_box(body)
    if key not in _BOXES:
        _BOXES[key] = _vertex_box(body)
    return _BOXES[key]


def _vertex_box(body: sapien.render.RenderBodyComponent) -> tuple[np.ndarray, np.ndarray] | None:
    corners = []
    for shape in body.render_shapes:
        parts = getattr(shape, "parts", None)
        if not parts:
            continue
        v = np.concatenate([np.asarray(p.vertices, np.float64) for p in parts]) * np.asarray(shape.scale)
        m = _transform(shape.local_pose)
        corners.append(v @ m[:3, :3].T + m[:3, 3])
    if not corners:
        return None
    v = np.concatenate(corners)
    return 0.5 * (v.min(0) + v.max(0)), 0.5 * (v.max(0) - v.min(0))


def sight_planes(eye: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """(F, 4) facet planes (unit outward normal n, offset d) of the convex hull of a camera's optical
    centre ``eye`` (3,) and the box ``low`` … ``high`` (world, m): a point x lies inside when n · x + d ≤ 0
    for every facet. Every ray from the camera to a point of the box runs inside this hull."""
    corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1]) for z in (low[2], high[2])])
    return ConvexHull(np.vstack([corners, eye])).equations


def frustum_planes(model_matrix: np.ndarray, intrinsic: np.ndarray, width: int, height: int,
                   near: float, far: float) -> np.ndarray:
    """(6, 4) planes (unit outward normal n, offset d) of a pinhole camera's view frustum in world
    coordinates: a point x lies inside when n · x + d ≤ 0 for all six.

    ``model_matrix``: camera-to-world 4 × 4 in the OpenGL convention (x right, y up, looking along −z),
    as SAPIEN's ``get_model_matrix``; ``intrinsic``: 3 × 3 pixel intrinsics; ``near`` / ``far``: m.
    """
    fx, fy, cx, cy = intrinsic[0, 0], intrinsic[1, 1], intrinsic[0, 2], intrinsic[1, 2]
    # image bounds as slopes (x / depth, y / depth), the wider side of each axis (conservative)
    tx, ty = max(cx, width - cx) / fx, max(cy, height - cy) / fy
    # camera frame, depth = −z: right x + tx·z ≤ 0, left −x + tx·z ≤ 0, top / bottom alike in y,
    # near z + near ≤ 0, far −z − far ≤ 0
    cam = np.array([[1.0, 0.0, tx, 0.0], [-1.0, 0.0, tx, 0.0], [0.0, 1.0, ty, 0.0], [0.0, -1.0, ty, 0.0],
                    [0.0, 0.0, 1.0, near], [0.0, 0.0, -1.0, -far]])
    cam /= np.linalg.norm(cam[:, :3], axis=1, keepdims=True)
    rot, t = model_matrix[:3, :3], model_matrix[:3, 3]
    n_w = cam[:, :3] @ rot.T                                   # world plane: n_w = R n, d_w = d − n_w · t
    return np.concatenate([n_w, (cam[:, 3] - n_w @ t)[:, None]], axis=1)


class SensorRobotCulling:
    """Hide, while the sensor cameras capture, the robot links that cannot reach a valid point (module docstring).

    Built once per scene from the robot's ManiSkill ``Link`` structs (CPU backend, one scene), the sensor
    cameras (ManiSkill ``Camera`` sensors, fixed in the world: their sight hulls are computed once) and
    the box ``low`` … ``high`` (world, m) outside which the observation flags points invalid.
    """

    def __init__(self, links, cameras, low: np.ndarray, high: np.ndarray, margin: float = CULL_MARGIN) -> None:
        self.bodies: list[sapien.render.RenderBodyComponent] = []
        self.names: list[str] = []
        centres, halves = [], []
        for link in links:
            entity = link._objs[0].entity
            body = entity.find_component_by_type(sapien.render.RenderBodyComponent)
            box = None if body is None else bounding_box(body)
            if box is None:
                continue
            self.bodies.append(body)
            self.names.append(link.name)
            centres.append(box[0])
            halves.append(box[1] + margin)
        self._centres = np.array(centres).reshape(-1, 3)
        self._halves = np.array(halves).reshape(-1, 3)
        low, high = np.asarray(low, np.float64) - margin, np.asarray(high, np.float64) + margin
        self._hulls = []
        for cam in cameras:
            if getattr(cam.config, "mount", None) is not None:
                raise ValueError(f"camera {cam.config.uid!r} is mounted on an actor and moves; the culling "
                                 "needs cameras fixed in the world (use sensor_robot='full')")
            c = cam.camera
            model = c.get_model_matrix()[0].numpy().astype(np.float64)
            frustum = frustum_planes(model, c.get_intrinsic_matrix()[0].numpy().astype(np.float64),
                                     int(c.width), int(c.height), float(c.near), float(c.far))
            self._hulls.append((frustum, sight_planes(model[:3, 3], low, high)))

    def in_sight(self) -> np.ndarray:
        """(L,) bool per link of :attr:`names`: True unless, for every camera, a plane of its view frustum
        or a facet of its sight hull separates the link's bounding box (at the link's current pose)."""
        poses = np.array([_transform(b.entity.pose) for b in self.bodies]).reshape(-1, 4, 4)
        rot = poses[:, :3, :3]                                           # (links, 3, 3) box axes as columns
        centre = np.einsum("lij,lj->li", rot, self._centres) + poses[:, :3, 3]
        seen = np.zeros(len(self.bodies), bool)
        for frustum, hull in self._hulls:
            inside = np.ones(len(self.bodies), bool)
            for planes in (frustum, hull):
                n = planes[:, :3]
                dist = centre @ n.T + planes[:, 3]                           # (links, planes) signed distances
                # the box's reach along each normal: sum over its axes of |n · axis| × half-extent
                reach = np.einsum("lpj,lj->lp", np.abs(np.einsum("pi,lij->lpj", n, rot)), self._halves)
                inside &= np.all(dist <= reach, axis=1)                   # no plane separates the box
            seen |= inside
        return seen

    @contextmanager
    def hidden_out_of_sight(self) -> Iterator[int]:
        """Within the block the visible links out of every camera's sight are hidden (their visibility
        restored afterwards); yields how many."""
        hide = [(b, b.visibility) for b, seen in zip(self.bodies, self.in_sight()) if not seen and b.visibility > 0]
        for b, _ in hide:
            b.visibility = 0.0
        try:
            yield len(hide)
        finally:
            for b, visibility in hide:
                b.visibility = visibility
