"""Tests for the analytic antipodal proposer (grasp_models.antipodal) and its Panda hand model."""

from __future__ import annotations

import numpy as np
import pytest

from grasp_models import AntipodalProposer, PandaHandModel
from grasp_models.panda_hand import PAD_Z_MAX, HandPairs, between_pads
from graspenvs.grasp_set import PANDA_MAX_WIDTH, GraspSet, frame_from_axes

TABLE_CLEARANCE = 0.002
CONE_DEG = np.degrees(np.arctan(0.5))


# ---------------------------------------------------------------------- synthetic scenes
def table(half: float = 0.2, step: float = 0.004) -> tuple[np.ndarray, np.ndarray]:
    g = np.arange(-half, half + 1e-9, step)
    X, Y = np.meshgrid(g, g)
    p = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    return p, np.tile([0.0, 0.0, 1.0], (len(p), 1))


def box(size, center_xy=(0.0, 0.0), step: float = 0.003) -> tuple[np.ndarray, np.ndarray]:
    """Visible faces (no bottom) of an axis-aligned box standing on z = 0, with outward normals."""
    size = np.asarray(size, dtype=float)
    pts, nrm = [], []
    for axis in range(3):
        o0, o1 = [i for i in range(3) if i != axis]
        A, B = np.meshgrid(np.arange(-size[o0] / 2, size[o0] / 2 + 1e-9, step),
                           np.arange(-size[o1] / 2, size[o1] / 2 + 1e-9, step))
        for sgn in (-1.0, 1.0):
            if axis == 2 and sgn < 0:
                continue
            p = np.zeros((A.size, 3))
            p[:, o0], p[:, o1], p[:, axis] = A.ravel(), B.ravel(), sgn * size[axis] / 2
            n = np.zeros_like(p)
            n[:, axis] = sgn
            pts.append(p)
            nrm.append(n)
    p = np.concatenate(pts)
    p += [center_xy[0], center_xy[1], size[2] / 2]
    return p, np.concatenate(nrm)


def cylinder(r: float, h: float, center_xy=(0.0, 0.0), step: float = 0.003) -> tuple[np.ndarray, np.ndarray]:
    nth = int(2 * np.pi * r / step)
    T, Z = np.meshgrid(np.arange(nth) * 2 * np.pi / nth, np.arange(0, h + 1e-9, step))
    side = np.stack([r * np.cos(T.ravel()), r * np.sin(T.ravel()), Z.ravel()], axis=1)
    side_n = np.stack([np.cos(T.ravel()), np.sin(T.ravel()), np.zeros(T.size)], axis=1)
    X, Y = np.meshgrid(np.arange(-r, r + 1e-9, step), np.arange(-r, r + 1e-9, step))
    m = X.ravel() ** 2 + Y.ravel() ** 2 <= r * r
    top = np.stack([X.ravel()[m], Y.ravel()[m], np.full(m.sum(), h)], axis=1)
    p = np.concatenate([side, top]) + [center_xy[0], center_xy[1], 0.0]
    return p, np.concatenate([side_n, np.tile([0.0, 0.0, 1.0], (len(top), 1))])


def scene(*objects):
    parts = [table(), *objects]
    pts = np.concatenate([p for p, _ in parts])
    nrm = np.concatenate([n for _, n in parts])
    seg = np.concatenate([np.full(len(p), -1 if i == 0 else 10 * i) for i, (p, _) in enumerate(parts)])
    return pts, nrm, seg


def assert_valid_set(g: GraspSet, pts: np.ndarray, k: int = 64) -> None:
    assert 0 < len(g) <= k
    assert np.all(np.diff(g.scores) <= 1e-12), "not sorted by score"
    assert np.all((g.scores >= 0) & (g.scores <= 1))
    np.testing.assert_allclose(np.linalg.norm(g.quats_wxyz, axis=1), 1.0, atol=1e-9)
    assert np.all(g.widths <= 0.08 + 1e-12)
    hand = PandaHandModel()
    R = g.rotations
    assert np.all(hand.count_collisions(pts, g.positions, R, g.widths) == 0), "cloud point inside the hand"
    assert np.all(hand.min_world_z(g.positions, R, g.widths) >= TABLE_CLEARANCE - 1e-9), "hand below table"
    assert np.all(R[:, 2, 2] <= 0.3 + 1e-9), "approach from below"


# ---------------------------------------------------------------------- hand model
def test_hand_model_finger_vs_closing_region():
    hand = PandaHandModel()
    w = 0.04
    pts = np.array([
        [0.0, 0.0, 0.0],            # centre, between the pads
        [0.0, 0.0195, 0.0],         # just inside the closing region, at the pad face
        [0.0, 0.0205, 0.0],         # just inside the +y finger pad
        [0.0, -0.0205, 0.005],      # just inside the -y finger pad
        [0.0, 0.0370, 0.0],         # beyond the pad's 15.2 mm thickness (pad only, fingertip level)
        [0.0, 0.0, -0.06],          # inside the palm
        [0.0, 0.0, -0.02],          # between the fingers, below the palm face: free
        [0.0, 0.0205, PAD_Z_MAX + 0.001],  # beyond the fingertip
    ])
    hit = hand.collision_mask(pts, w)
    np.testing.assert_array_equal(hit, [False, False, True, True, False, True, False, False])
    region = PandaHandModel.closing_region_mask(pts, w)
    np.testing.assert_array_equal(region, [True, True, False, False, False, False, False, False])
    # Opening wider moves the fingers out: the old finger point is now between the pads.
    assert not hand.collision_mask(pts[2:3], 0.06)[0]


def test_hand_model_min_world_z_top_down():
    hand = PandaHandModel()
    R = frame_from_axes(np.array([[0.0, 0.0, -1.0]]), np.array([[0.0, 1.0, 0.0]]))
    zmin = hand.min_world_z(np.array([[0.1, 0.0, 0.05]]), R, np.array([0.04]))
    np.testing.assert_allclose(zmin, 0.05 - PAD_Z_MAX, atol=1e-9)  # fingertips are lowest
    # Horizontal approach: the 0.2 m-wide hand hangs 0.104 m below the TCP if closing is vertical.
    R2 = frame_from_axes(np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]]))
    z2 = hand.min_world_z(np.array([[0.0, 0.0, 0.05]]), R2, np.array([0.04]))
    assert z2[0] < 0.05 - 0.1


def test_hand_near_mask_holds_every_box_and_pairs_match_hits():
    """``near_mask`` (the proposers' cheap pre-filter) keeps every point that any finer test could
    count, at any opening, re-centring shift and retreat within its bounds; ``HandPairs`` gives the
    same hits as ``hits`` at each shifted height. Points are drawn densely around the hand, so a
    box left out of the union would show up (the wrist's, the fingers' or the pads')."""
    hand = PandaHandModel(include_wrist=True, padding=0.003)
    rng = np.random.default_rng(0)
    n = 200_000
    x = rng.uniform(-0.12, 0.12, n).astype(np.float32)
    y = rng.uniform(-0.25, 0.25, n).astype(np.float32)
    z = rng.uniform(-0.25, 0.05, n).astype(np.float32)
    w = rng.uniform(0.0, PANDA_MAX_WIDTH, n).astype(np.float32)
    shift = rng.uniform(-0.04, 0.04, n).astype(np.float32)
    back = rng.choice(np.array([0.0, 0.01, 0.02], np.float32), n)
    near = hand.near_mask(x, y, z, y_shift=0.04, z_back=0.02)
    ys, zs = y - shift, z + back  # the jaw re-centred by `shift`, the TCP moved back by `back`
    counted = hand.hits(x, ys, zs, w) | between_pads(x, ys, zs, w)
    assert counted.sum() > 10_000 and (~near).sum() > 10_000  # both sides are populated
    assert not np.any(counted & ~near), "near_mask dropped a point a finer test counts"
    # Without shifts the mask is tighter: some of the points above lie outside it.
    assert (hand.near_mask(x, y, z) < near).any()
    pairs = HandPairs(hand, x, y, w)
    for d in (0.0, 0.01, 0.02):
        np.testing.assert_array_equal(pairs.hits(z + np.float32(d)), hand.hits(x, y, z + np.float32(d), w))


# ---------------------------------------------------------------------- proposer on single objects
@pytest.mark.parametrize("with_normals", [True, False])
def test_box_5x3x8(with_normals):
    pts, nrm, _ = scene(box((0.05, 0.03, 0.08)))
    g = AntipodalProposer().propose(pts, nrm if with_normals else None)
    assert_valid_set(g, pts)
    c = g.rotations[:, :, 1]
    # Closing axis ⟂ to a pair of vertical faces: the x (5 cm) or y (3 cm) axis.
    face_axis = np.argmax(np.abs(c), axis=1)
    assert np.all(face_axis < 2), "closing along z (top face has no opposite face)"
    ang = np.degrees(np.arccos(np.clip(np.abs(c).max(axis=1), 0, 1)))
    assert np.all(ang[:10] <= 10.0), ang[:10]
    assert np.all(ang <= CONE_DEG + 2.0)
    extent = np.where(face_axis == 0, 0.05, 0.03)
    assert np.all(g.widths >= extent - 1e-9)
    # TCP inside the footprint, contacts at most at the top.
    assert np.all(np.abs(g.positions[:, 0]) <= 0.025 + 1e-9)
    assert np.all(np.abs(g.positions[:, 1]) <= 0.015 + 1e-9)
    assert np.all(g.positions[:, 2] <= 0.08 + 0.01)
    # The best grasps are (near) top-down.
    assert g.approach_dirs[0, 2] < -0.85
    assert np.all(g.object_ids == -1)


def test_cylinder():
    pts, _, _ = scene(cylinder(0.03, 0.10, center_xy=(0.05, -0.02)))
    g = AntipodalProposer().propose(pts)
    assert_valid_set(g, pts)
    c = g.rotations[:, :, 1]
    assert np.all(np.abs(c[:, 2]) < np.sin(np.radians(CONE_DEG + 2)))
    # The closing line passes close to the cylinder axis.
    rel = g.positions[:, :2] - [0.05, -0.02]
    ch = c[:, :2] / np.linalg.norm(c[:, :2], axis=1, keepdims=True)
    perp = np.abs(rel[:, 0] * ch[:, 1] - rel[:, 1] * ch[:, 0])
    assert np.all(perp < 0.03 * np.sin(np.radians(CONE_DEG)) + 0.004)
    assert np.all(g.widths >= 0.06 - 1e-3)


@pytest.mark.parametrize("with_normals", [True, False])
def test_too_wide_cube_has_no_grasp_across_faces(with_normals):
    pts, nrm, _ = scene(box((0.12, 0.12, 0.12)))
    g = AntipodalProposer().propose(pts, nrm if with_normals else None)
    assert np.all(g.widths <= 0.08 + 1e-12)
    if len(g):
        c = g.rotations[:, :, 1]
        across = (np.abs(c[:, :2]).max(axis=1) > np.cos(np.radians(10))) & np.all(
            np.abs(g.positions[:, :2]) < 0.05, axis=1)
        assert not across.any(), "grasp across a 12 cm cube"
        assert_valid_set(g, pts)


def test_table_only_and_empty_give_empty():
    prop = AntipodalProposer()
    assert len(prop.propose(np.zeros((0, 3)))) == 0
    t, tn = table()
    assert len(prop.propose(t)) == 0
    assert len(prop.propose(t, tn, segmentation=np.full(len(t), -1))) == 0
    assert isinstance(prop.propose(t[:5]), GraspSet)


def test_input_errors():
    prop = AntipodalProposer()
    pts, nrm, seg = scene(box((0.05, 0.03, 0.08)))
    bad = pts.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        prop.propose(bad)
    with pytest.raises(ValueError, match="shape"):
        prop.propose(pts[:, :2])
    with pytest.raises(ValueError, match="shape"):
        prop.propose(pts.ravel())
    with pytest.raises(ValueError):
        prop.propose(pts, nrm[:-1])
    with pytest.raises(ValueError, match="segmentation"):
        prop.propose(pts, segmentation=seg[:-1])
    with pytest.raises(ValueError, match="segmentation"):
        prop.propose(pts, segmentation=seg.astype(float))
    with pytest.raises(ValueError):
        AntipodalProposer(num_grasps=0)


def test_determinism():
    pts, _, seg = scene(box((0.05, 0.03, 0.08)), cylinder(0.025, 0.09, center_xy=(0.1, 0.0)))
    rng = np.random.default_rng(3)
    pts = pts + rng.normal(0.0, 0.0008, pts.shape)
    a = AntipodalProposer(seed=7).propose(pts, segmentation=seg)
    b = AntipodalProposer(seed=7).propose(pts, segmentation=seg)
    c = AntipodalProposer(seed=0).propose(pts, segmentation=seg, rng=np.random.default_rng(7))
    assert len(a) > 0
    for x in (b, c):
        for k in ("positions", "quats_wxyz", "widths", "scores", "object_ids"):
            np.testing.assert_array_equal(getattr(a, k), getattr(x, k))


def test_segmentation_ids_and_spread_in_clutter():
    # Two objects 1.5 cm apart: a box (id 10) and a cylinder (id 20), plus a too-wide cube (id 30).
    pts, _, seg = scene(box((0.05, 0.03, 0.08)), cylinder(0.025, 0.09, center_xy=(0.0, 0.055)),
                          box((0.12, 0.12, 0.12), center_xy=(-0.15, -0.1)))
    g = AntipodalProposer().propose(pts, segmentation=seg)
    assert_valid_set(g, pts)
    assert set(np.unique(g.object_ids)) == {10, 20}, np.unique(g.object_ids)
    obj = seg >= 0
    for i in range(len(g)):
        local = (pts[obj] - g.positions[i]) @ g.rotations[i]
        between = PandaHandModel.closing_region_mask(local, g.widths[i])
        ids, counts = np.unique(seg[obj][between], return_counts=True)
        assert ids[np.argmax(counts)] == g.object_ids[i]
    # Without a segmentation, ids are unknown but grasps are the same kind.
    g2 = AntipodalProposer().propose(pts)
    assert_valid_set(g2, pts)
    assert np.all(g2.object_ids == -1)


def test_nms_spreads_grasps():
    pts, nrm, _ = scene(box((0.05, 0.03, 0.08)))
    g = AntipodalProposer(num_grasps=20).propose(pts, nrm)
    assert len(g) <= 20
    R = g.rotations
    for i in range(len(g)):
        for j in range(i):
            close = np.linalg.norm(g.positions[i] - g.positions[j]) < 0.01
            same_a = R[i, :, 2] @ R[j, :, 2] > np.cos(np.radians(20))
            same_c = abs(R[i, :, 1] @ R[j, :, 1]) > np.cos(np.radians(20))
            assert not (close and same_a and same_c), (i, j)


def test_noisy_pile_is_collision_free():
    rng = np.random.default_rng(0)
    pts, _, _ = scene(box((0.05, 0.03, 0.08)), cylinder(0.03, 0.1, center_xy=(0.09, 0.03)),
                          box((0.04, 0.06, 0.05), center_xy=(0.03, -0.09)),
                          cylinder(0.02, 0.15, center_xy=(-0.07, -0.06)))
    pts = pts + rng.normal(0.0, 0.001, pts.shape)
    prop = AntipodalProposer()
    g = prop.propose(pts)
    assert len(g) >= 32
    assert_valid_set(g, pts)


def test_approach_limit_is_respected():
    pts, nrm, _ = scene(cylinder(0.02, 0.15))
    g = AntipodalProposer(num_grasps=200, max_approach_z=-0.6).propose(pts, nrm)
    assert len(g) > 0
    assert np.all(g.approach_dirs[:, 2] <= -0.6 + 1e-9)
    # Default limit: the tall cylinder also gets near-horizontal grasps, never ones from below.
    g2 = AntipodalProposer(num_grasps=200).propose(pts, nrm)
    assert g2.approach_dirs[:, 2].max() > -0.1
    assert np.all(g2.approach_dirs[:, 2] <= 0.3 + 1e-9)
