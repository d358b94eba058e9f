"""Place candidates (A²-style, privileged) and the place-phase policies; no simulator needed."""

from __future__ import annotations

import numpy as np
import pytest

from grasp_models.place_proposer import HELD_RADIUS_RANGE, NEAR_MAX_CENTRE, PlaceProposer
from graspenvs.place_set import KIND_FREE, KIND_IN, KIND_NEAR, PlaceSet
from graspenvs.relations import Footprint
from policies import make_policy


def _box_cloud(cx: float, cy: float, sx: float, sy: float, h: float, n: int = 400, seed: int = 0) -> np.ndarray:
    """Points on the top face of a box standing on the table."""
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(cx - sx / 2, cx + sx / 2, n), rng.uniform(cy - sy / 2, cy + sy / 2, n), np.full(n, h)]


def _scene():
    table = np.c_[np.random.default_rng(1).uniform(-0.3, 0.15, (3000, 2)), np.zeros(3000)]
    box = _box_cloud(-0.10, 0.0, 0.12, 0.06, 0.07)
    can = _box_cloud(0.05, 0.15, 0.06, 0.06, 0.12, seed=2)
    held = _box_cloud(-0.30, 0.0, 0.045, 0.045, 0.30, n=50, seed=3)
    pts = np.r_[table, box, can, held]
    seg = np.r_[np.full(len(table), -1), np.zeros(len(box)), np.ones(len(can)), np.full(len(held), 2)].astype(int)
    return pts, seg


def test_candidates_inside_footprints_and_in_the_free_ring():
    pts, seg = _scene()
    ps = PlaceProposer().propose(pts, segmentation=seg, rng=np.random.default_rng(0), held_index=2)
    assert isinstance(ps, PlaceSet) and set(ps.kinds) == {KIND_IN, KIND_NEAR, KIND_FREE}
    assert 2 not in ps.object_ids  # never a candidate for the held object
    box_fp = Footprint.of_vertices(pts[seg == 0])
    for i in np.flatnonzero(ps.object_ids == 0):
        d = box_fp.signed_distance(ps.positions[i])
        if ps.kinds[i] == KIND_IN:
            assert d < 0 and abs(ps.positions[i, 2] - 0.07) < 1e-6  # on the box top
        else:
            assert 0.02 < d <= 0.15 and ps.positions[i, 2] == 0.0  # on the table, in the ring
    np.testing.assert_allclose(np.linalg.norm(ps.quats_wxyz, axis=1), 1.0)
    a = ps.action(0)
    assert a.shape == (8,) and a[7] == 0.0


def test_a_boxed_in_reference_gets_its_freest_ring_spots():
    # reference 0 (6 cm square, 5 cm tall) between two 10 cm-tall slabs 1.5 cm from its sides and one
    # behind it: its only open side is a channel along +x, 9 cm wide — no free disc as wide as the
    # 5 cm held object, a 4.5 cm one in the channel's middle
    table = np.c_[np.random.default_rng(1).uniform(-0.3, 0.15, (3000, 2)), np.zeros(3000)]
    parts = [_box_cloud(-0.10, 0.0, 0.06, 0.06, 0.05)]
    for k, (x, y, sx, sy) in enumerate([(-0.10, 0.195, 0.40, 0.30), (-0.10, -0.195, 0.40, 0.30),
                                        (-0.25, 0.0, 0.16, 0.09)]):
        parts.append(_box_cloud(x, y, sx, sy, 0.10, n=4000, seed=10 + k))
    held = _box_cloud(0.10, -0.30, 0.10, 0.10, 0.30, n=80, seed=3)  # ~5 cm from its centre
    pts = np.concatenate([table, *parts, held])
    seg = np.concatenate([np.full(len(table), -1), *[np.full(len(q), i) for i, q in enumerate(parts)],
                          np.full(len(held), 9)]).astype(int)
    ps = PlaceProposer().propose(pts, segmentation=seg, rng=np.random.default_rng(0), held_index=9)
    near = np.flatnonzero((ps.object_ids == 0) & (ps.kinds == KIND_NEAR))
    assert len(near) > 0
    fp = Footprint.of_vertices(parts[0])
    tall = np.concatenate(parts[1:])[:, :2]
    free = [np.linalg.norm(np.r_[tall, parts[0][:, :2]] - ps.positions[i, :2], axis=1).min() for i in near]
    assert all(0.025 <= f < 0.055 for f in free)  # at least half the held radius, never strictly free
    assert all(0.0 < fp.signed_distance(ps.positions[i]) <= 0.14 for i in near)  # "near" with a margin
    best = near[int(np.argmax(ps.scores[near]))]
    assert ps.positions[best, 0] > -0.07 and abs(ps.positions[best, 1]) < 0.01  # mid-channel
    assert max(free) > 0.04
    # scored below any strictly free ring spot (0.9 − 2 × gap, the gap at most 14 cm − the held radius)
    assert ps.scores[near].max() <= 0.5 < 0.9 - 2 * (NEAR_MAX_CENTRE - HELD_RADIUS_RANGE[0])


def test_place_proposer_is_deterministic_and_privileged():
    pts, seg = _scene()
    p = PlaceProposer()
    a = p.propose(pts, segmentation=seg, rng=np.random.default_rng(5), held_index=2)
    b = p.propose(pts, segmentation=seg, rng=np.random.default_rng(5), held_index=2)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.kinds, b.kinds)
    with pytest.raises(ValueError, match="privileged"):
        p.propose(pts)
    bad = pts.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError):
        p.propose(bad, segmentation=seg)


def test_oracle_place_takes_the_candidate_of_the_relation_kind_on_a_reference():
    ps = PlaceSet.from_yaws(np.zeros((4, 3)), np.zeros(4), [0.9, 0.5, 0.4, 0.3], [1, 0, 0, -1],
                            [KIND_IN, KIND_IN, KIND_NEAR, KIND_FREE])
    pol = make_policy("oracle")
    pol.reset(seed=0)
    info = {"phase": "place", "relation_region": "in", "reference_indices": [0], "attempts": 0, "lifted_object": -1}
    assert pol.act({}, ps, info) == 1
    assert pol.act({}, ps, {**info, "relation_region": "out"}) == 2
    assert make_policy("top_score").act({}, ps, info) == 0


def test_place_set_rejects_unknown_kinds_and_subsets_keep_kinds():
    with pytest.raises(ValueError, match="unknown place kinds"):
        PlaceSet.from_yaws(np.zeros((1, 3)), [0.0], [1.0], [0], ["under"])
    ps = PlaceSet.from_yaws(np.zeros((3, 3)), [0.0, 0.5, 1.0], [1, 2, 3], [0, 1, 2], [KIND_IN, KIND_NEAR, KIND_FREE])
    sub = ps[np.array([2, 0])]
    assert isinstance(sub, PlaceSet) and list(sub.kinds) == [KIND_FREE, KIND_IN]
    np.testing.assert_allclose(sub.yaws, [1.0, 0.0])


def test_oracle_place_falls_back_to_the_table_spot_nearest_the_reference():
    ps = PlaceSet.from_yaws(np.array([[0, 0, 0.05], [0.3, 0, 0], [0.1, 0, 0], [0.25, 0, 0]]), np.zeros(4),
                            [1.0, 0.9, 0.1, 0.1], [0, 1, -1, -1], [KIND_IN, KIND_NEAR, KIND_FREE, KIND_FREE])
    info = {"phase": "place", "relation_region": "out", "reference_indices": [0], "attempts": 0, "lifted_object": -1}
    assert make_policy("oracle").act({}, ps, info) == 2


def test_a_stated_place_zone_keeps_candidates_and_the_policy_points_on_its_objects():
    from graspenvs.grasp_primitive import pose_action_space
    from graspenvs.proposals import phase_region, propose_for_phase, sample_scene_points

    pts, seg = _scene()  # the box's centre is at y = 0, the can's at y = 0.15, the held one in the hand
    obs = {"points": pts.astype(np.float32), "segmentation": seg, "valid": np.ones(len(pts), np.int8),
           "rgb": np.zeros((len(pts), 3), np.uint8)}
    info = {"phase": "place", "held_index": 2, "place_region": [-0.40, 0.05, 0.25, 0.45]}
    assert phase_region(info) == info["place_region"] and phase_region({"phase": "grasp"}) is None
    zoned = propose_for_phase(obs, info, None, PlaceProposer(), np.random.default_rng(0), pose_action_space())
    whole = propose_for_phase(obs, {**info, "place_region": None}, None, PlaceProposer(), np.random.default_rng(0),
                              pose_action_space())
    assert 0 in whole.object_ids and set(zoned.object_ids) <= {1, -1} and 1 in zoned.object_ids
    assert np.all(zoned.positions[zoned.object_ids == -1, 1] >= 0.05)  # free spots inside the zone too
    points, mask = sample_scene_points(obs, 256, np.random.default_rng(0), region=info["place_region"])
    assert mask.sum() > 0 and np.all(points[mask > 0, 1] >= 0.05)


def test_spots_at_the_place_zone_edge_clear_objects_just_outside_it():
    from graspenvs.grasp_primitive import pose_action_space
    from graspenvs.proposals import propose_for_phase

    # the reference (1, a 6 cm can) stands 4 cm inside the zone's edge (y = 0.05); a box (0) lies just
    # outside it: its top reaches y = 0.03, so a held disc centred on the zone's edge would sit on it
    table = np.c_[np.random.default_rng(1).uniform(-0.3, 0.15, (3000, 2)), np.zeros(3000)]
    box = _box_cloud(-0.10, 0.0, 0.20, 0.06, 0.05)
    can = _box_cloud(-0.10, 0.12, 0.06, 0.06, 0.12, seed=2)
    held = _box_cloud(-0.30, -0.20, 0.045, 0.045, 0.30, n=50, seed=3)
    pts = np.r_[table, box, can, held]
    seg = np.r_[np.full(len(table), -1), np.zeros(len(box)), np.ones(len(can)), np.full(len(held), 2)].astype(int)
    obs = {"points": pts.astype(np.float32), "segmentation": seg, "valid": np.ones(len(pts), np.int8),
           "rgb": np.zeros((len(pts), 3), np.uint8)}
    info = {"phase": "place", "held_index": 2, "place_region": [-0.40, 0.05, 0.25, 0.45]}
    r_held = float(np.max(np.linalg.norm(held[:, :2] - held[:, :2].mean(axis=0), axis=1)))
    near_box = 0
    for seed in range(5):
        ps = propose_for_phase(obs, info, None, PlaceProposer(), np.random.default_rng(seed), pose_action_space())
        assert set(ps.object_ids) <= {1, -1} and KIND_NEAR in ps.kinds[ps.object_ids == 1]  # the zone's object only
        table_spots = (ps.kinds == KIND_FREE) | ((ps.kinds == KIND_NEAR) & (ps.scores > 0.5))  # strictly free ones
        gap = np.linalg.norm(ps.positions[table_spots, None, :2] - box[None, :, :2], axis=-1).min(axis=1)
        assert np.all(gap > r_held), (seed, gap.min())  # the held object's footprint clears the box
        near_box += int(np.sum(gap < NEAR_MAX_CENTRE))
    assert near_box > 0  # spots beside the box were still offered, where they clear it


def test_in_candidates_lie_where_the_reference_carries_the_held_object():
    from grasp_models.place_proposer import supported

    rng = np.random.default_rng(0)
    # an L of two flat bars (3 cm wide): its bounding-box centre lies over the table, not over a bar
    bar_a = np.c_[rng.uniform(-0.05, 0.05, 400), rng.uniform(-0.05, -0.02, 400), np.full(400, 0.02)]
    bar_b = np.c_[rng.uniform(-0.05, -0.02, 400), rng.uniform(-0.05, 0.05, 400), np.full(400, 0.02)]
    ell = np.r_[bar_a, bar_b]
    assert not supported(np.array([0.0, 0.0]), ell, 0.02) and supported(np.array([0.0, -0.035]), ell, 0.02)
    # a ring (tape): a held object wider than its hole rests across it, centred
    ang, rad = rng.uniform(0, 2 * np.pi, 800), rng.uniform(0.018, 0.03, 800)
    ring = np.c_[rad * np.cos(ang), rad * np.sin(ang), np.full(800, 0.025)]
    assert supported(np.zeros(2), ring, 0.025) and not supported(np.zeros(2), ring, 0.012)
    held = _box_cloud(-0.30, 0.3, 0.045, 0.045, 0.30, n=50, seed=3)
    pts = np.r_[ell + [0.0, 0.1, 0.0], held]
    seg = np.r_[np.zeros(len(ell)), np.full(len(held), 1)].astype(int)
    ps = PlaceProposer().propose(pts, segmentation=seg, rng=np.random.default_rng(0), held_index=1)
    inside = ps.kinds == KIND_IN
    assert inside.sum() == 3
    for xy in ps.positions[inside, :2]:
        assert supported(xy, ell + [0.0, 0.1, 0.0], 0.015)
