"""Spatial relations of a place instruction, judged on the **settled** scene after a physical place.

A² judges a place decision on a height map without executing it; we execute the place and judge
where the object came to rest. Vocabulary (A², see docs/protocol.md), by split:

=========  ======================  ================================  ==========================
region     seen (and val)          unseen                            val-novel (neither split)
=========  ======================  ================================  ==========================
in         on, in, to              upside, on top of                 onto, atop
out        near, around, next to   beside, close to, surrounding to  alongside, by, adjacent to
=========  ======================  ================================  ==========================

* **in-region** holds when the placed object's centre (xy) lies over the reference's footprint,
  the object touches the reference and rests on it (not on the table).
* **out-region** holds when the object rests on the table, its centre is outside the reference's
  footprint and at most ``NEAR_MAX_DISTANCE`` from it, and it is not lying on another object.

Any scene object with the reference's label is a valid reference; the verdict is the best over them.
The footprint of an object is the convex hull of its collision vertices projected on the table (xy).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

IN_REGION = "in"
OUT_REGION = "out"
RELATIONS: dict[str, dict[str, str]] = {
    "seen": {"on": IN_REGION, "in": IN_REGION, "to": IN_REGION,
             "near": OUT_REGION, "around": OUT_REGION, "next to": OUT_REGION},
    "unseen": {"upside": IN_REGION, "on top of": IN_REGION,
               "beside": OUT_REGION, "close to": OUT_REGION, "surrounding to": OUT_REGION},
}
RELATIONS["val"] = dict(RELATIONS["seen"])  # validation scenes use seen words only (docs/protocol.md)
# The validation vocabulary (the val scenes reworded in words of neither split, graspenvs.novel_words)
RELATIONS["val-novel"] = {"onto": IN_REGION, "atop": IN_REGION,
                          "alongside": OUT_REGION, "by": OUT_REGION, "adjacent to": OUT_REGION}

# The centre may overhang the reference's footprint by this much (m) and still count as "over" it:
# hulls come from collision vertices, and a resting object's centre shifts by ~1 cm when it settles.
FOOTPRINT_MARGIN = 0.01
# A² samples its "near" candidates 5-15 cm from the reference; 15 cm is the outer edge of that ring,
# measured here from the reference footprint to the placed object's centre (m).
NEAR_MAX_DISTANCE = 0.15
# Lowest point (m above the table top) up to which an object counts as "on the table (or low)":
# the collision shells of resting objects sit within a few mm of z = 0.
ON_TABLE_MAX_BOTTOM = 0.012
# Below this centre height (m) the object has fallen off the table (the table top is at z = 0).
OFF_TABLE_Z = -0.02
# Contact forces (N) below this are numerical noise, not support.
SUPPORT_MIN_FORCE = 0.05


def relation_region(relation: str, split: str | None = None) -> str:
    """``"in"`` or ``"out"`` for a relation word; ``split`` restricts the vocabulary to that split.

    Raises:
        ValueError: unknown relation (or not in ``split``'s vocabulary), or unknown split.
    """
    if split is not None and split not in RELATIONS:
        raise ValueError(f"unknown split {split!r}; expected one of {sorted(RELATIONS)}")
    vocab = RELATIONS[split] if split is not None else {w: r for words in RELATIONS.values() for w, r in words.items()}
    if relation not in vocab:
        raise ValueError(f"unknown relation {relation!r}"
                         f"{f' for split {split!r}' if split else ''}; expected one of {sorted(vocab)}")
    return vocab[relation]


@dataclass(frozen=True)
class Footprint:
    """Convex polygon (counter-clockwise xy vertices, m) of an object on the table."""

    polygon: np.ndarray

    @classmethod
    def of_vertices(cls, vertices: np.ndarray) -> Footprint:
        xy = np.asarray(vertices, dtype=np.float64)[:, :2]
        try:
            hull = ConvexHull(xy)
            return cls(xy[hull.vertices])
        except (QhullError, ValueError):  # degenerate (a line or a point): keep the extreme points
            return cls(xy[[int(np.argmin(xy[:, 0])), int(np.argmax(xy[:, 0]))]])

    def signed_distance(self, point: np.ndarray) -> float:
        """Distance (m) from ``point`` (xy) to the polygon boundary; negative inside."""
        p = np.asarray(point, dtype=np.float64)[:2]
        a, b = self.polygon, np.roll(self.polygon, -1, axis=0)
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
        dist = float(np.min(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))
        if len(self.polygon) < 3:
            return dist
        cross = ab[:, 0] * (p[1] - a[:, 1]) - ab[:, 1] * (p[0] - a[:, 0])
        return -dist if np.all(cross >= 0) else dist


@dataclass(frozen=True)
class RelationVerdict:
    """The verdict and the measurements behind it (distances in m)."""

    holds: bool
    relation: str
    region: str
    reference_index: int          # the reference object the verdict was made against (-1 none)
    footprint_distance: float     # centre to that reference's footprint, negative = over it
    touches_reference: bool
    touches_table: bool
    bottom_height: float          # lowest point of the placed object above the table top
    on_other_object: bool         # supported by a scene object that is not the reference
    fell_off_table: bool

    def to_info(self) -> dict:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()}


def judge_relation(relation: str, placed_vertices: np.ndarray, placed_contacts: dict[str, float],
                   references: dict[int, np.ndarray]) -> RelationVerdict:
    """Judge ``relation`` for a settled placed object against every valid reference object.

    Args:
        relation: a relation word of either split (see :data:`RELATIONS`).
        placed_vertices: (M, 3) world-frame collision vertices of the placed object, m.
        placed_contacts: contact forces on the placed object per partner, N, as returned by
            :meth:`ClutterTableEnv.contacts_of` (``"table"``, ``"ground"``, ``"obj<j>"`` ...).
        references: scene index → (M_j, 3) world-frame vertices of each object with the reference label.

    Returns:
        The verdict against the reference that satisfies the relation, or else the nearest one.
    """
    region = relation_region(relation)
    if not references:
        raise ValueError("judge_relation needs at least one reference object")
    v = np.asarray(placed_vertices, dtype=np.float64)
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    bottom = float(v[:, 2].min())
    supports = {k for k, f in placed_contacts.items() if f >= SUPPORT_MIN_FORCE}
    touches_table = "table" in supports
    fell = bool(centre[2] < OFF_TABLE_Z or ("ground" in supports and not touches_table))
    verdicts = []
    for j, ref_vertices in references.items():
        d = Footprint.of_vertices(ref_vertices).signed_distance(centre)
        touches_ref = f"obj{j}" in supports
        ref_bottom = float(np.asarray(ref_vertices)[:, 2].min())
        others = {k for k in supports if k.startswith("obj") and k != f"obj{j}"}
        # "on another object": touching a non-reference object while resting above the table.
        on_other = bool(others) and bottom > ON_TABLE_MAX_BOTTOM
        if region == IN_REGION:
            holds = (d <= FOOTPRINT_MARGIN and touches_ref and not touches_table and not fell
                     and centre[2] > ref_bottom)
        else:
            holds = (0.0 < d <= NEAR_MAX_DISTANCE and touches_table and bottom <= ON_TABLE_MAX_BOTTOM
                     and not on_other and not fell)
        verdicts.append(RelationVerdict(bool(holds), relation, region, int(j), float(d), touches_ref,
                                        touches_table, bottom, on_other, fell))
    return max(verdicts, key=lambda r: (r.holds, -abs(r.footprint_distance)))
