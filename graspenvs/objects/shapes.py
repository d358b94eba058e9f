"""Procedural object geometry: every object is a list of **convex** parts.

All lengths are in **metres**. The z axis is up: an object is generated in the pose in which it
naturally rests on a table. :func:`build_parts` returns the parts translated so that the object's
origin is the centre of its axis-aligned bounding box.

Each part is the convex hull of a point set (trimesh / qhull), so it is convex, watertight and has
outward normals by construction. The union of the parts is also the visual mesh.

Round things are deliberately low-poly (10–16-sided prisms, icosphere subdivision 1 ellipsoids):
PhysX has no rolling friction, so near-perfect cylinders and spheres roll away forever.

Geometry dicts (``{"kind": ..., ...}``), every kind also accepting the optional keys
``"center": [x, y, z]`` (translation, m, applied last; ignored at the top level because of the
final centring) and ``"axis": "x" | "y" | "z"`` (maps the local +z axis onto that world axis by a
cyclic permutation of coordinates, applied before the translation):

* ``box``: ``size`` [x, y, z].
* ``prism``: regular ``sides``-gon prism, ``radius`` (circumradius), ``height``, optional ``phase``
  (rad, angle of the first vertex from +x; default 0).
* ``frustum``: like ``prism`` with ``radius_bottom`` / ``radius_top``.
* ``stack``: frusta stacked along +z, ``sides``, ``sections`` = [[r_bottom, r_top, height], ...].
* ``vessel``: open container (cup, mug, bowl): ``profile`` = [[r_outer, z], ...] bottom to rim,
  ``wall`` and ``bottom`` thickness, ``sides``; optional ``handle`` = {``radius`` (arc radius),
  ``thickness`` (square cross-section side), ``segments``, ``z`` (arc centre height, default
  mid-height)} on the +x side. Parts: a bottom disc, one convex wedge per side and profile segment,
  a chain of convex handle segments.
* ``annulus``: thick ring (tape roll): ``radius_inner``, ``radius_outer``, ``height``, ``sides``.
* ``torus``: ``major_radius``, ``minor_radius``, ``segments``, ``tube_sides`` — one hull per segment.
* ``ellipsoid``: ``radii`` [a, b, c], icosphere with ``subdivisions`` (default 1).
* ``hull_spheres``: one convex hull around several ellipsoids: ``nodes`` = [{``center``,
  ``radius`` (float or [a, b, c])}, ...].
* ``chain``: consecutive hulls of neighbouring nodes (same ``nodes`` format) — bananas, handles.
* ``star``: extruded ``points``-pointed star, ``radius_outer``, ``radius_inner``, ``height``; a
  central polygon prism plus one triangular prism per point.
* ``pyramid``: square base ``base`` (side), ``height``.
* ``wedge``: right-triangle profile in xz (``length`` along x, ``height`` at x = -length/2 falling
  to zero at +length/2), extruded ``width`` along y.
* ``hull``: the convex hull of ``points`` = [[x, y, z], ...] (at least 4, not coplanar) — e.g. a bar
  turned about z, or a random blob (:mod:`graspenvs.objects.randomised`).
* ``compound``: ``parts`` = [geometry dict, ...] (recursive).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import trimesh

Geometry = dict[str, Any]

_BUILDERS: dict[str, Callable[[Geometry], list[np.ndarray]]] = {}


def _builder(kind: str):
    def deco(fn):
        _BUILDERS[kind] = fn
        return fn

    return deco


def geometry_kinds() -> tuple[str, ...]:
    """Names of the procedural geometry kinds understood by :func:`build_parts`."""
    return tuple(sorted(_BUILDERS))


# ---------------------------------------------------------------------------------------------
# point-set helpers (each part is described by a point cloud and becomes its convex hull)
# ---------------------------------------------------------------------------------------------


def _ngon(radius: float, sides: int, z: float = 0.0, phase: float = 0.0) -> np.ndarray:
    """(sides, 3) vertices of a regular polygon (circumradius ``radius``, m) at height ``z``."""
    a = phase + 2.0 * np.pi * np.arange(sides) / sides
    return np.stack([radius * np.cos(a), radius * np.sin(a), np.full(sides, float(z))], axis=1)


_UNIT_ICO: dict[int, np.ndarray] = {}


def _unit_icosphere(subdivisions: int) -> np.ndarray:
    """Icosphere vertices rescaled so that the extent is exactly [-1, 1] on every axis."""
    if subdivisions not in _UNIT_ICO:
        v = np.asarray(trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0).vertices)
        v = v / np.abs(v).max(axis=0)
        _UNIT_ICO[subdivisions] = v
    return _UNIT_ICO[subdivisions]


def _ellipsoid_points(center: Sequence[float], radius: float | Sequence[float], subdivisions: int = 1):
    r = np.broadcast_to(np.asarray(radius, dtype=float), (3,))
    return _unit_icosphere(subdivisions) * r + np.asarray(center, dtype=float)


def _frustum_points(r0: float, r1: float, z0: float, z1: float, sides: int, phase: float = 0.0):
    return np.concatenate([_ngon(r0, sides, z0, phase), _ngon(r1, sides, z1, phase)])


def _ring_wedge(r_in0, r_out0, z0, r_in1, r_out1, z1, a0, a1) -> np.ndarray:
    """8 points of one angular wedge [a0, a1] of a ring between heights z0 and z1."""
    pts = []
    for a in (a0, a1):
        c, s = np.cos(a), np.sin(a)
        for r, z in ((r_in0, z0), (r_out0, z0), (r_in1, z1), (r_out1, z1)):
            pts.append((r * c, r * s, z))
    return np.asarray(pts, dtype=float)


def _nodes(geometry: Geometry) -> list[tuple[np.ndarray, Any]]:
    return [(np.asarray(n["center"], dtype=float), n["radius"]) for n in geometry["nodes"]]


# ---------------------------------------------------------------------------------------------
# kinds: each returns a list of point sets (one per convex part) in the local frame
# ---------------------------------------------------------------------------------------------


@_builder("box")
def _box(g: Geometry) -> list[np.ndarray]:
    h = np.asarray(g["size"], dtype=float) / 2.0
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    return [corners * h]


@_builder("prism")
def _prism(g: Geometry) -> list[np.ndarray]:
    r, h = float(g["radius"]), float(g["height"])
    return [_frustum_points(r, r, -h / 2, h / 2, int(g.get("sides", 12)), float(g.get("phase", 0.0)))]


@_builder("frustum")
def _frustum(g: Geometry) -> list[np.ndarray]:
    h = float(g["height"])
    return [_frustum_points(float(g["radius_bottom"]), float(g["radius_top"]), -h / 2, h / 2,
                            int(g.get("sides", 12)), float(g.get("phase", 0.0)))]


@_builder("stack")
def _stack(g: Geometry) -> list[np.ndarray]:
    sides, phase = int(g.get("sides", 12)), float(g.get("phase", 0.0))
    out, z = [], 0.0
    for r0, r1, h in g["sections"]:
        out.append(_frustum_points(float(r0), float(r1), z, z + float(h), sides, phase))
        z += float(h)
    return out


@_builder("vessel")
def _vessel(g: Geometry) -> list[np.ndarray]:
    sides = int(g.get("sides", 14))
    wall, bottom = float(g["wall"]), float(g["bottom"])
    prof = [(float(r), float(z)) for r, z in g["profile"]]
    if len(prof) < 2:
        raise ValueError("vessel profile needs at least 2 points")
    z_base = prof[0][1]
    out = [_frustum_points(prof[0][0], _radius_at(prof, z_base + bottom), z_base, z_base + bottom, sides)]
    angles = 2.0 * np.pi * np.arange(sides + 1) / sides
    for (r0, z0), (r1, z1) in itertools.pairwise(prof):
        for a0, a1 in itertools.pairwise(angles):
            out.append(_ring_wedge(r0 - wall, r0, z0, r1 - wall, r1, z1, a0, a1))
    handle = g.get("handle")
    if handle:
        out.extend(_handle(handle, prof))
    return out


def _radius_at(prof: list[tuple[float, float]], z: float) -> float:
    zs = [p[1] for p in prof]
    rs = [p[0] for p in prof]
    return float(np.interp(z, zs, rs))


def _handle(h: Geometry, prof: list[tuple[float, float]]) -> list[np.ndarray]:
    """Semicircular handle on +x: a chain of convex segments with a square cross-section."""
    z_lo, z_hi = prof[0][1], prof[-1][1]
    zc = float(h.get("z", (z_lo + z_hi) / 2))
    R, t, n = float(h["radius"]), float(h["thickness"]) / 2.0, int(h.get("segments", 6))
    xc = _radius_at(prof, zc) - float(h.get("inset", 0.0))
    out = []
    angles = np.linspace(-np.pi / 2, np.pi / 2, n + 1)
    for a0, a1 in itertools.pairwise(angles):
        pts = []
        for a in (a0, a1):
            c, s = np.cos(a), np.sin(a)
            centre = np.array([xc + R * c, 0.0, zc + R * s])
            radial = np.array([c, 0.0, s])
            for dr in (-t, t):
                for dy in (-t, t):
                    pts.append(centre + dr * radial + np.array([0.0, dy, 0.0]))
        out.append(np.asarray(pts))
    return out


@_builder("annulus")
def _annulus(g: Geometry) -> list[np.ndarray]:
    sides = int(g.get("sides", 16))
    ri, ro, h = float(g["radius_inner"]), float(g["radius_outer"]), float(g["height"])
    angles = 2.0 * np.pi * np.arange(sides + 1) / sides
    return [_ring_wedge(ri, ro, -h / 2, ri, ro, h / 2, a0, a1) for a0, a1 in itertools.pairwise(angles)]


@_builder("torus")
def _torus(g: Geometry) -> list[np.ndarray]:
    R, r = float(g["major_radius"]), float(g["minor_radius"])
    n, m = int(g.get("segments", 12)), int(g.get("tube_sides", 8))
    tube = 2.0 * np.pi * np.arange(m) / m
    out = []
    angles = 2.0 * np.pi * np.arange(n + 1) / n
    for a0, a1 in itertools.pairwise(angles):
        pts = []
        for a in (a0, a1):
            rr = R + r * np.cos(tube)
            pts.append(np.stack([rr * np.cos(a), rr * np.sin(a), r * np.sin(tube)], axis=1))
        out.append(np.concatenate(pts))
    return out


@_builder("ellipsoid")
def _ellipsoid(g: Geometry) -> list[np.ndarray]:
    return [_ellipsoid_points((0.0, 0.0, 0.0), g["radii"], int(g.get("subdivisions", 1)))]


@_builder("hull_spheres")
def _hull_spheres(g: Geometry) -> list[np.ndarray]:
    sub = int(g.get("subdivisions", 1))
    return [np.concatenate([_ellipsoid_points(c, r, sub) for c, r in _nodes(g)])]


@_builder("chain")
def _chain(g: Geometry) -> list[np.ndarray]:
    sub = int(g.get("subdivisions", 1))
    nodes = [_ellipsoid_points(c, r, sub) for c, r in _nodes(g)]
    if len(nodes) < 2:
        raise ValueError("chain needs at least 2 nodes")
    return [np.concatenate([a, b]) for a, b in itertools.pairwise(nodes)]


@_builder("star")
def _star(g: Geometry) -> list[np.ndarray]:
    k = int(g.get("points", 5))
    ro, ri, h = float(g["radius_outer"]), float(g["radius_inner"]), float(g["height"])
    phase = float(g.get("phase", np.pi / 2))  # first point towards +y
    inner = _ngon(ri, k, 0.0, phase + np.pi / k)  # inner vertices between the points
    out = [np.concatenate([inner + [0, 0, -h / 2], inner + [0, 0, h / 2]])]
    for i in range(k):
        a = phase + 2.0 * np.pi * i / k
        tip = np.array([ro * np.cos(a), ro * np.sin(a), 0.0])
        tri = np.stack([inner[i - 1], inner[i], tip])
        out.append(np.concatenate([tri + [0, 0, -h / 2], tri + [0, 0, h / 2]]))
    return out


@_builder("pyramid")
def _pyramid(g: Geometry) -> list[np.ndarray]:
    b, h = float(g["base"]) / 2.0, float(g["height"])
    pts = [[sx * b, sy * b, 0.0] for sx in (-1, 1) for sy in (-1, 1)] + [[0.0, 0.0, h]]
    return [np.asarray(pts, dtype=float)]


@_builder("wedge")
def _wedge(g: Geometry) -> list[np.ndarray]:
    L, H, W = float(g["length"]) / 2.0, float(g["height"]), float(g["width"]) / 2.0
    tri = [(-L, 0.0), (L, 0.0), (-L, H)]
    return [np.asarray([[x, y, z] for x, z in tri for y in (-W, W)], dtype=float)]


@_builder("hull")
def _hull(g: Geometry) -> list[np.ndarray]:
    pts = np.asarray(g["points"], dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4:
        raise ValueError(f"hull needs >= 4 points of 3 coordinates, got shape {pts.shape}")
    return [pts]


@_builder("compound")
def _compound(g: Geometry) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    for sub in g["parts"]:
        out.extend(_point_sets(sub))
    return out


# ---------------------------------------------------------------------------------------------
# public entry point
# ---------------------------------------------------------------------------------------------

# local z → world axis, as cyclic permutations (proper rotations: det = +1)
_AXIS_PERM = {"z": (0, 1, 2), "x": (2, 0, 1), "y": (1, 2, 0)}


def _point_sets(g: Geometry) -> list[np.ndarray]:
    kind = g.get("kind")
    if kind not in _BUILDERS:
        raise ValueError(f"unknown geometry kind {kind!r}; known kinds: {', '.join(geometry_kinds())}")
    sets = _BUILDERS[kind](g)
    axis = g.get("axis", "z")
    if axis not in _AXIS_PERM:
        raise ValueError(f"axis must be one of x, y, z, not {axis!r}")
    if axis != "z":
        # world[i] = local[perm[i]]: for "x", world x = local z, world y = local x, world z = local y
        perm = list(_AXIS_PERM[axis])
        sets = [p[:, perm] for p in sets]
    centre = np.asarray(g.get("center", (0.0, 0.0, 0.0)), dtype=float)
    return [p + centre for p in sets]


def build_parts(geometry: Geometry) -> list[trimesh.Trimesh]:
    """Build the convex parts of a procedural object.

    Args:
        geometry: a geometry dict (see the module docstring), lengths in metres.

    Returns:
        The convex, watertight parts (metres), translated together so that the centre of the
        axis-aligned bounding box of their union is the origin. Deterministic: the same dict
        always gives the same vertices.

    Raises:
        ValueError: unknown kind / axis or malformed parameters.
    """
    sets = _point_sets(geometry)
    parts = []
    for pts in sets:
        mesh = trimesh.convex.convex_hull(np.round(pts, 9))
        if mesh.volume <= 0:
            raise ValueError(f"degenerate part in geometry {geometry.get('kind')!r}")
        parts.append(mesh)
    lo = np.min([p.bounds[0] for p in parts], axis=0)
    hi = np.max([p.bounds[1] for p in parts], axis=0)
    shift = -(lo + hi) / 2.0
    for p in parts:
        p.apply_translation(shift)
    return parts


def merged_mesh(parts: Sequence[trimesh.Trimesh]) -> trimesh.Trimesh:
    """The union of the parts as one (possibly self-intersecting) triangle mesh, for rendering."""
    return trimesh.util.concatenate(list(parts))


def extents(parts: Sequence[trimesh.Trimesh]) -> np.ndarray:
    """Bounding-box extents (x, y, z) of the union of the parts, metres."""
    lo = np.min([p.bounds[0] for p in parts], axis=0)
    hi = np.max([p.bounds[1] for p in parts], axis=0)
    return hi - lo
