"""The gymnasium contract: ``gymnasium.utils.env_checker.check_env`` in full, on what ``gym.make`` returns.

Every sample of the ``Box(8)`` action space is a valid action (the quaternion is normalised, a
pose out of reach is a failed attempt), so the checker's steps with ``action_space.sample()`` run
unchanged, as do its step-determinism check (``info`` holds no wall-clock values) and its render
checks for the modes this machine offers.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import top_down_action
from gymnasium.utils import env_checker

SMALL = {"num_objects": 4, "camera_width": 32, "camera_height": 32}


@pytest.mark.parametrize("env_id, kwargs", [
    ("graspenvs/ClutterPick-v0", SMALL),
    ("graspenvs/ClutterPlace-v0", {**SMALL, "num_objects": 3}),
    ("graspenvs/ClutterPickPlace-v0", {**SMALL, "place_objects": 2}),
])
def test_gymnasium_check_env_in_full(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    try:
        env_checker.check_env(env)
    finally:
        env.close()


def test_every_sampled_action_is_accepted(small_env):
    small_env.action_space.seed(0)
    small_env.reset(seed=1)
    for _ in range(12):
        action = small_env.action_space.sample()
        _, _, terminated, truncated, info = small_env.step(action)
        executed = np.asarray(info["executed_action"])
        np.testing.assert_allclose(executed[:3], action[:3], atol=1e-6)
        assert abs(np.linalg.norm(executed[3:7]) - 1.0) < 1e-6
        if terminated or truncated:
            small_env.reset(seed=1)


def test_step_determinism_with_valid_action(small_env):
    action = top_down_action(0.02, 0.01, 0.03)
    small_env.reset(seed=7)
    o1, r1, te1, tr1, i1 = small_env.step(action)
    small_env.reset(seed=7)
    o2, r2, te2, tr2, i2 = small_env.step(action)
    assert env_checker.data_equivalence(o1, o2, exact=True)
    assert (r1, te1, tr1) == (r2, te2, tr2)
    assert i1 == i2  # no wall-clock values in info ...
    assert small_env.get_wrapper_attr("last_timing")["attempt_time_s"] > 0  # ... they are here


def test_action_space_bounds_and_dtype(small_env):
    space = small_env.action_space
    assert space.shape == (8,) and space.dtype == np.float32
    assert space.contains(top_down_action(0.0, 0.0, 0.03))


def test_vector_env_runs_one_simulator_per_process():
    from graspenvs.gym_env import make_vector_env

    venv = make_vector_env(num_envs=2, num_objects=4, camera_width=32, camera_height=32)
    try:
        obs, info = venv.reset(seed=[1, 2])
        assert obs["points"].shape == (2, 3 * 32 * 32, 3) and len(obs["instruction"]) == 2
        assert list(info["objects_initial"]) == [4, 4] or min(info["objects_initial"]) >= 3
        obs, reward, _term, _trunc, info = venv.step(np.stack([top_down_action(0.3, 0.4, 0.03)] * 2))
        assert list(info["attempts"]) == [1, 1] and reward.shape == (2,)
    finally:
        venv.close()


def test_rgb_array_render_is_an_image_of_the_scene():
    import gymnasium as gym

    env = gym.make("graspenvs/ClutterPick-v0", num_objects=3, camera_width=32, camera_height=32,
                   render_mode="rgb_array")
    try:
        env.reset(seed=0)
        frame = env.render()
        assert frame.shape == (512, 512, 3) and frame.dtype == np.uint8
        assert frame.std() > 10  # a real picture (table, robot, objects), not a blank buffer
    finally:
        env.close()



def test_maniskill_level_env_spaces_are_honest(small_env):
    # env.unwrapped is ManiSkill's batched-torch API (num_envs = 1), not a Gymnasium env to use
    # directly; its spaces still describe what its step takes and its observation holds.
    from gymnasium.utils.passive_env_checker import check_action_space, check_observation_space
    from mani_skill.utils import common

    u = small_env.unwrapped
    assert u.single_action_space == small_env.action_space and u.action_space.shape == (1, 8)
    check_action_space(u.action_space)
    check_observation_space(u.observation_space)  # no empty Dict left
    small_env.reset(seed=2)
    u.action_space.seed(3)
    obs, reward, _terminated, _truncated, info = u.step(u.action_space.sample())
    assert u.observation_space.contains(common.to_numpy(obs))
    assert info["attempts"] == 1 and reward.shape == (1,)
