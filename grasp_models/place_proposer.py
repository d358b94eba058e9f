"""Place candidates from the fused point cloud and the (privileged) segmentation, as in A².

For every object footprint on the table: ``per_object_in`` candidates inside it (for on / in / to:
spots where the object's top would carry the held one — points of the top surface under the held
object's footprint surround the spot — first, nearest the footprint's centre first; then its centre
and points part-way towards its rim) and ``per_object_near`` in the free ring around it (for near /
next to ...; an object with no free ring spot as wide as the held object gets its freest ring spots,
scored lower), plus ``free_spots`` free table spots. A candidate is a pose for the **held
object** (:class:`graspenvs.place_set.PlaceSet`): centre xy, z = the height of the surface under it
read from the cloud, yaw 0 (the object keeps its heading in the hand). Deterministic given the rng.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from grasp_models.pointcloud import validate_points
from graspenvs.place_set import KIND_FREE, KIND_IN, KIND_NEAR, PlaceSet
from graspenvs.proposals import in_region
from graspenvs.relations import NEAR_MAX_DISTANCE, Footprint
from graspenvs.table import OBJECT_MIN_Z

SURFACE_RADIUS = 0.015      # m: the surface height at a spot = highest object point this close (xy)
FREE_MIN_HEIGHT = 0.01      # m: a spot is free when no object point within the held radius is higher
HELD_RADIUS_RANGE = (0.02, 0.08)  # m: clip of the held object's radius estimated from its points
DEFAULT_HELD_RADIUS = 0.04  # m: when the held object is not visible
NEAR_MIN_GAP = 0.005        # m of free table at least between the held object's rim and the reference's
NEAR_MAX_CENTRE = NEAR_MAX_DISTANCE - 0.01  # m: ring candidates keep 1 cm inside the "near" relation's edge
NEAR_TRIES = 24             # ring spots tried per wanted "near" candidate (crowded tables need many)
# A reference with no free ring spot at the held radius (a crowded place zone, a tilted held object
# whose points reach far from their centre) gets its freest ring spots instead: a fixed grid of
# FREEST_ANGLES directions × FREEST_OFFSETS distances from its footprint (m; 3 cm inside the "near"
# relation's edge, for the landing's error), no rng draw (the other candidates stay the same), kept
# where the free radius is at least FREEST_MIN_FRACTION × the held radius (and FREEST_MIN_RADIUS m).
FREEST_ANGLES = 36
FREEST_OFFSETS = np.linspace(0.02, NEAR_MAX_DISTANCE - 0.03, 6)
FREEST_MIN_FRACTION = 0.5
FREEST_MIN_RADIUS = 0.02
IN_TRIES = 16               # extra spots on each object's points tried for supported "in" candidates
SUPPORT_BAND = 0.01         # m below a spot's top height within which points carry the held object
SUPPORT_RADIUS = (0.6, 0.015, 0.04)  # × held radius, clipped to [min, max] m: the footprint that rests
SUPPORT_MARGIN = 0.003      # m the spot lies inside the carrying points' hull (centre of mass over them)


def supported(xy: np.ndarray, points: np.ndarray, radius: float) -> bool:
    """Whether an object resting at ``xy`` on top of the object whose points are ``points`` (M, 3) would
    be carried: the points under a disc of ``radius`` around ``xy`` that lie within ``SUPPORT_BAND`` of
    the highest one there surround ``xy`` (its centre of mass over their convex hull)."""
    near = points[np.linalg.norm(points[:, :2] - xy, axis=1) <= radius]
    if len(near) < 3:
        return False
    top = near[near[:, 2] >= near[:, 2].max() - SUPPORT_BAND]
    return len(top) >= 3 and Footprint.of_vertices(top).signed_distance(xy) <= -SUPPORT_MARGIN


class PlaceProposer:
    """Privileged place candidates (needs the segmentation, like A²'s).

    Args:
        per_object_in / per_object_near: candidates per object inside its footprint / in its ring.
        free_spots: free table candidates without a reference.
        region_low, region_high: (x, y) bounds (m, world) of the table region candidates may use
            (default: where the Panda's top-down IK reaches, see bench/reach_grid.py).
        seed: default rng seed when ``propose`` gets none.
    """

    def __init__(self, per_object_in: int = 3, per_object_near: int = 3, free_spots: int = 6,
                 region_low: tuple[float, float] = (-0.30, -0.38), region_high: tuple[float, float] = (0.15, 0.38),
                 seed: int = 0):
        self.per_object_in, self.per_object_near, self.free_spots = per_object_in, per_object_near, free_spots
        self.region_low, self.region_high = np.asarray(region_low, float), np.asarray(region_high, float)
        self.seed = seed

    def propose(self, points: np.ndarray, normals: np.ndarray | None = None,
                segmentation: np.ndarray | None = None, rng: np.random.Generator | None = None,
                colors: np.ndarray | None = None, held_index: int = -1, region=None) -> PlaceSet:
        """Place candidates for the scene in ``points`` (N, 3 world, m) with ``segmentation`` (N,).

        ``held_index`` is the scene index of the object in the hand (its points are ignored and give
        its radius). ``region`` (x_min, y_min, x_max, y_max), m: the zone the task places in (e.g.
        pick-n-place's place zone): candidates are made for the objects whose points' centroid lies in
        it, and table spots (ring and free) stay inside it as well as inside ``region_low`` …
        ``region_high``; the points of every object, in the zone or not, decide where a spot is free
        (a spot at the zone's edge must clear an object just outside it). ``normals`` and ``colors`` are unused (the shared proposer
        signature).

        Raises:
            ValueError: no segmentation, shapes that do not match, NaN/inf points.
        """
        pts = validate_points(points)
        if segmentation is None:
            raise ValueError("the place proposer is privileged: it needs the segmentation (privileged=True)")
        seg = np.asarray(segmentation).reshape(-1)
        if seg.shape[0] != len(pts):
            raise ValueError(f"segmentation has {seg.shape[0]} entries but points has {len(pts)}")
        rng = np.random.default_rng(self.seed) if rng is None else rng
        low, high = self.region_low, self.region_high
        if region is not None:
            low, high = np.maximum(low, np.asarray(region[:2], float)), np.minimum(high, np.asarray(region[2:], float))
        held_pts = pts[seg == held_index] if held_index >= 0 else pts[:0]
        if len(held_pts):
            r_held = float(np.max(np.linalg.norm(held_pts[:, :2] - held_pts[:, :2].mean(axis=0), axis=1)))
            r_held = float(np.clip(r_held, *HELD_RADIUS_RANGE))
        else:
            r_held = DEFAULT_HELD_RADIUS
        is_obj = (seg >= 0) & (seg != held_index) & (pts[:, 2] > OBJECT_MIN_Z)
        obstacles = pts[is_obj]
        references = np.unique(seg[is_obj])
        if region is not None:  # candidates for the zone's objects; obstacles are every object's points
            references = [j for j in references if in_region(pts[seg == j].mean(axis=0, keepdims=True), region)[0]]
        tree = cKDTree(obstacles[:, :2]) if len(obstacles) else None
        tall = obstacles[obstacles[:, 2] > FREE_MIN_HEIGHT, :2]
        tall_tree = cKDTree(tall) if len(tall) else None

        def height_at(xy: np.ndarray, radius: float) -> float:
            if tree is None:
                return 0.0
            idx = tree.query_ball_point(xy, radius)
            return float(obstacles[idx, 2].max()) if idx else 0.0

        def inside_region(xy: np.ndarray) -> bool:
            return bool(np.all(xy >= low) and np.all(xy <= high))

        r_support = float(np.clip(SUPPORT_RADIUS[0] * r_held, *SUPPORT_RADIUS[1:]))
        out_p, out_s, out_o, out_k = [], [], [], []
        for j in references:
            obj = pts[is_obj & (seg == j)]
            obj_xy = obj[:, :2]
            c = 0.5 * (obj_xy.min(axis=0) + obj_xy.max(axis=0))
            extent = max(float(np.max(np.linalg.norm(obj_xy - c, axis=1))), 1e-3)
            spots = [c] + [c + 0.4 * (obj_xy[k] - c)
                           for k in rng.choice(len(obj_xy), size=self.per_object_in - 1, replace=True)]
            spots += [obj_xy[k] for k in rng.choice(len(obj_xy), size=IN_TRIES, replace=True)]
            dist = [float(np.linalg.norm(xy - c)) / extent for xy in spots]
            carried = [supported(xy, obj, r_support) for xy in spots]
            # supported spots first, nearest the centre first; then the centre and the part-way spots
            order = sorted(range(len(spots)), key=lambda k: (not carried[k], dist[k] if carried[k] else k))
            for k in order[: self.per_object_in]:
                xy = spots[k]
                out_p.append([xy[0], xy[1], height_at(xy, SURFACE_RADIUS)])
                out_s.append((1.0 - 0.5 * dist[k]) if carried[k] else 0.3 * max(0.0, 1.0 - dist[k]))
                out_o.append(int(j))
                out_k.append(KIND_IN)
            found = 0
            for angle in rng.uniform(0, 2 * np.pi, size=NEAR_TRIES * self.per_object_near):
                d = np.array([np.cos(angle), np.sin(angle)])
                reach = float(np.max((obj_xy - c) @ d))  # footprint extent along d
                # the gap grows as needed on a crowded table, up to the relation's edge
                gap = rng.uniform(NEAR_MIN_GAP, max(NEAR_MIN_GAP, NEAR_MAX_CENTRE - r_held))
                xy = c + (reach + r_held + gap) * d
                if not inside_region(xy) or height_at(xy, r_held + 0.005) > FREE_MIN_HEIGHT:
                    continue
                out_p.append([xy[0], xy[1], 0.0])
                out_s.append(0.9 - 2.0 * gap)  # closer to the reference = more clearly "near"
                out_o.append(int(j))
                out_k.append(KIND_NEAR)
                found += 1
                if found == self.per_object_near:
                    break
            if found == 0 and tall_tree is not None:
                for xy, share in self._freest_ring_spots(obj_xy, c, tall_tree, r_held, inside_region):
                    out_p.append([xy[0], xy[1], 0.0])
                    out_s.append(0.5 * share)  # ≤ 0.5: below every strictly free ring spot (≥ 0.66)
                    out_o.append(int(j))
                    out_k.append(KIND_NEAR)
        found = 0
        for _ in range(20 * self.free_spots):
            if found == self.free_spots:
                break
            xy = rng.uniform(low, high)
            if height_at(xy, r_held + 0.005) > FREE_MIN_HEIGHT:
                continue
            out_p.append([xy[0], xy[1], 0.0])
            out_s.append(0.1)
            out_o.append(-1)
            out_k.append(KIND_FREE)
            found += 1
        if not out_p:
            return PlaceSet.empty()
        return PlaceSet.from_yaws(np.asarray(out_p), np.zeros(len(out_p)), np.asarray(out_s),
                                  np.asarray(out_o, dtype=np.int64), out_k)

    def _freest_ring_spots(self, obj_xy: np.ndarray, centre: np.ndarray, tall_tree: cKDTree, r_held: float,
                           inside_region) -> list[tuple[np.ndarray, float]]:
        """Up to ``per_object_near`` (xy, free share) ring spots of one object, freest first: the
        :data:`FREEST_ANGLES` × :data:`FREEST_OFFSETS` grid around its footprint (offset = the held
        object's centre to the footprint, m), inside the region, free radius (xy distance to the nearest
        object point higher than ``FREE_MIN_HEIGHT``) at least ``FREEST_MIN_FRACTION`` × ``r_held``.
        The free share is the free radius over the strictly free one (``r_held`` + 5 mm), capped at 1;
        ties go to the spot nearest the reference."""
        spots, offsets = [], []
        for angle in np.linspace(0.0, 2 * np.pi, FREEST_ANGLES, endpoint=False):
            d = np.array([np.cos(angle), np.sin(angle)])
            reach = float(np.max((obj_xy - centre) @ d))
            for offset in FREEST_OFFSETS:
                xy = centre + (reach + offset) * d
                if inside_region(xy):
                    spots.append(xy)
                    offsets.append(offset)
        if not spots:
            return []
        xy, offsets = np.asarray(spots), np.asarray(offsets)
        free = tall_tree.query(xy, k=1)[0]
        need = max(FREEST_MIN_RADIUS, FREEST_MIN_FRACTION * r_held)
        share = np.minimum(free / (r_held + 0.005), 1.0)  # a free radius beyond the held one's gains nothing
        order = np.lexsort((offsets, -share))  # freest first, then nearest the reference
        order = [k for k in order if free[k] >= need][: self.per_object_near]
        return [(xy[k], float(share[k])) for k in order]
