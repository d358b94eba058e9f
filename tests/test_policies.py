"""Policies choose from proposals by their rules (no simulator needed)."""

from __future__ import annotations

import numpy as np
import pytest

from graspenvs.grasp_set import GraspSet, frame_from_axes
from policies import GraspPolicy, make_policy


def _grasps(object_ids, scores, xs=None) -> GraspSet:
    k = len(scores)
    xs = np.arange(k) * 0.05 if xs is None else np.asarray(xs)
    R = np.repeat(frame_from_axes(np.array([0, 0, -1.0]), np.array([0, 1.0, 0]))[None], k, axis=0)
    return GraspSet.from_matrices(np.c_[xs, np.zeros(k), np.full(k, 0.03)], R, np.full(k, 0.06), scores, object_ids)


def test_oracle_takes_best_on_target_and_top_score_takes_best_overall():
    g = _grasps([0, 1, 2, 1], [0.9, 0.5, 0.3, 0.7])
    info = {"target_indices": [1], "attempts": 0, "lifted_object": -1}
    assert make_policy("oracle").act({}, g, info) == 3
    assert make_policy("top_score").act({}, g, info) == 0


def test_oracle_without_a_segmentation_falls_back_to_best_scored_when_no_proposal_is_on_a_target():
    g = _grasps([0, 2], [0.2, 0.8])
    assert make_policy("oracle").act({}, g, {"target_indices": [5], "attempts": 0, "lifted_object": -1}) == 1


def _cloud(centres: dict[int, tuple[float, float]]) -> dict:
    """An observation whose cloud holds a 2 cm square of points per object id, at the given xy (m)."""
    grid = np.stack(np.meshgrid(np.linspace(-0.01, 0.01, 5), np.linspace(-0.01, 0.01, 5)), -1).reshape(-1, 2)
    pts, seg = [], []
    for obj, (x, y) in centres.items():
        pts.append(np.c_[grid + [x, y], np.full(len(grid), 0.02)])
        seg += [obj] * len(grid)
    return {"points": np.concatenate(pts), "segmentation": np.array(seg), "valid": np.ones(len(seg), np.int8)}


def test_oracle_without_a_grasp_on_the_target_clears_its_nearest_neighbour():
    # target 5 (visible, no grasp on it) lies 3 cm from object 2 and 30 cm from object 0
    obs = _cloud({0: (0.30, 0.0), 2: (0.03, 0.0), 5: (0.0, 0.0)})
    g = _grasps([0, 2, 0], [0.9, 0.2, 0.8])
    pol = make_policy("oracle")
    assert pol.act(obs, g, {"target_indices": [5], "attempts": 0, "lifted_object": -1}) == 1
    # that grasp failed (nothing lifted) and is offered again: no other grasp on 2 → the next nearest
    assert pol.act(obs, g, {"target_indices": [5], "attempts": 1, "lifted_object": -1}) == 0
    # a target with no visible point: the best-scored grasp, as before
    hidden = _cloud({0: (0.30, 0.0), 2: (0.03, 0.0)})
    assert make_policy("oracle").act(hidden, g, {"target_indices": [5], "attempts": 0, "lifted_object": -1}) == 0


def test_oracle_turns_to_another_target_after_two_failed_grasps_of_one():
    # targets 1 and 2; object 1's grasps score higher but fail (nothing lifted), each at a new pose
    g = _grasps([1, 1, 1, 1, 2], [0.9, 0.8, 0.7, 0.6, 0.5])
    info = {"target_indices": [1, 2], "attempts": 0, "lifted_object": -1}
    pol = make_policy("oracle")
    assert pol.act({}, g, info) == 0
    assert pol.act({}, g, {**info, "attempts": 1}) == 1
    # two failures on object 1: the grasp on object 2 next, although object 1 has untried ones left
    assert pol.act({}, g, {**info, "attempts": 2}) == 4
    # object 2's only grasp failed too: back to object 1's untried grasps
    assert pol.act({}, g, {**info, "attempts": 3}) == 2
    # a single target keeps its attempts: the rule only orders acceptable targets
    one = make_policy("oracle")
    single = {"target_indices": [1], "attempts": 0, "lifted_object": -1}
    assert [one.act({}, g, {**single, "attempts": k}) for k in range(3)] == [0, 1, 2]
    # reset forgets the failures
    pol.reset(seed=0)
    assert pol.act({}, g, info) == 0


def test_failed_grasp_is_not_retried():
    pol = make_policy("top_score")
    pol.reset(seed=0)
    g = _grasps([0, 1], [0.9, 0.5])
    assert pol.act({}, g, {"attempts": 0, "lifted_object": -1}) == 0
    # the attempt failed (nothing lifted) and the proposer offers the same grasps again
    assert pol.act({}, g, {"attempts": 1, "lifted_object": -1}) == 1
    pol.reset(seed=0)
    assert pol.act({}, g, {"attempts": 0, "lifted_object": -1}) == 0


def test_random_policy_is_seeded_and_uniform():
    g = _grasps([0] * 4, [0.1, 0.2, 0.3, 0.4])
    a, b = make_policy("random", seed=3), make_policy("random", seed=3)
    picks = [a.act({}, g, {}) for _ in range(400)]
    assert picks == [b.act({}, g, {}) for _ in range(400)]
    assert set(np.bincount(picks, minlength=4) > 60) == {True}


def test_policies_share_the_interface_and_unknown_names_fail():
    for name in ("random", "top_score", "oracle"):
        assert isinstance(make_policy(name), GraspPolicy)
    with pytest.raises(ValueError, match="unknown policy"):
        make_policy("greedy")


def test_grasp_set_index_errors_are_clear():
    g = _grasps([0], [1.0])
    with pytest.raises(IndexError, match="out of range"):
        g.action(3)
