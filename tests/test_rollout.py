"""Rollout-loop guards that need no simulator."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from graspenvs.grasp_set import GraspSet
from graspenvs.proposals import within_action_space


def test_proposals_outside_the_action_bounds_never_reach_the_env():
    space = spaces.Box(np.array([-0.5, -0.5, 0.0, -1, -1, -1, -1, 0], np.float32),
                       np.array([0.4, 0.5, 0.5, 1, 1, 1, 1, 0.08], np.float32))
    pos = np.array([[0.0, 0.0, 0.02], [-0.6, 0.0, 0.02], [0.1, 0.2, 0.6], [0.39, -0.49, 0.01]])
    g = GraspSet(pos, np.tile([1.0, 0, 0, 0], (4, 1)), np.full(4, 0.05), np.arange(4.0), np.arange(4))
    kept = within_action_space(g, space)
    assert kept.object_ids.tolist() == [0, 3]
    assert within_action_space(kept, space) is kept  # nothing to drop: the same object comes back
