"""Fuzzing with a fixed seed: random valid actions always run, malformed actions and scene dicts only
ever give the documented errors (and change nothing), and the env keeps working afterwards.
A longer run: ``bench/fuzz.py``."""

from __future__ import annotations

import numpy as np
import pytest

from graspenvs.cases import load_cases
from graspenvs.fuzz import ACTION_ERRORS, SCENE_ERRORS, SCENE_MUTATIONS, malformed_action, malformed_scene


def _state(env):
    return [o.pose.raw_pose.clone() for o in env.unwrapped.objects]


def test_random_valid_and_malformed_actions(small_env):
    rng = np.random.default_rng(20261216)
    small_env.action_space.seed(5)
    small_env.reset(seed=9)
    for _ in range(10):
        kind, action = malformed_action(rng)
        before, attempts = _state(small_env), small_env.unwrapped.attempts
        with pytest.raises(ACTION_ERRORS):
            small_env.step(action)
        assert small_env.unwrapped.attempts == attempts, kind
        assert all(np.array_equal(a, b) for a, b in zip(before, _state(small_env))), kind
        _, _, terminated, truncated, info = small_env.step(small_env.action_space.sample())  # valid: runs
        assert info["attempts"] == attempts + 1
        if terminated or truncated:
            small_env.reset(seed=9)


def test_malformed_scenes_give_documented_errors_and_the_env_recovers(small_env):
    rng = np.random.default_rng(7)
    valid = load_cases("pick", "seen")[0].to_dict()
    seen = set()
    for _ in range(40):
        name, scene = malformed_scene(valid, rng)
        seen.add(name)
        with pytest.raises(SCENE_ERRORS):
            small_env.reset(seed=0, options={"scene": scene})
    assert seen == set(SCENE_MUTATIONS)  # every kind of defect was tried
    _, info = small_env.reset(seed=0, options={"scene": valid})  # a failed reset breaks nothing
    assert info["objects_initial"] == len(valid["object_ids"])
