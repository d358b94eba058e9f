"""The gymnasium contract (gymnasium.utils.env_checker), with one justified skip.

Skipped: ``check_env``'s steps with ``action_space.sample()``. A ``Box`` cannot express "unit
quaternion", so a sampled action is an invalid grasp and the env rightly raises ``ValueError``
(tested in test_pick_env). Every other check of ``check_env`` runs below, and the passive step
checker and step determinism run with valid grasp actions instead.
"""

from __future__ import annotations

import numpy as np
from conftest import top_down_action
from gymnasium.utils import env_checker
from gymnasium.utils.passive_env_checker import (
    check_action_space,
    check_observation_space,
    env_reset_passive_checker,
    env_step_passive_checker,
)


def test_env_checker_suite(small_env):
    env = small_env
    check_action_space(env.action_space)
    env_checker.check_space_limit(env.action_space, "action")
    check_observation_space(env.observation_space)
    env_checker.check_space_limit(env.observation_space, "observation")
    env_checker.check_seed_deprecation(env)
    env_checker.check_reset_return_info_deprecation(env)
    env_checker.check_reset_return_type(env)
    env_checker.check_reset_seed_determinism(env)
    env_checker.check_reset_options(env)
    env_reset_passive_checker(env, seed=0)
    env_step_passive_checker(env, top_down_action(0.0, 0.0, 0.03))


def test_step_determinism_with_valid_action(small_env):
    action = top_down_action(0.02, 0.01, 0.03)
    small_env.reset(seed=7)
    o1, r1, te1, tr1, i1 = small_env.step(action)
    small_env.reset(seed=7)
    o2, r2, te2, tr2, i2 = small_env.step(action)
    assert env_checker.data_equivalence(o1, o2, exact=True)
    assert (r1, te1, tr1) == (r2, te2, tr2)
    i1.pop("attempt_time_s"), i2.pop("attempt_time_s")  # wall-clock time differs by nature
    assert i1 == i2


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


def test_place_envs_pass_the_same_checks():
    import gymnasium as gym

    from graspenvs.place_primitive import yaw_quat_wxyz

    place = np.array([-0.05, -0.12, 0.0, *yaw_quat_wxyz(0.3), 0.0], dtype=np.float32)
    for env_id, kwargs, action in [
        ("graspenvs/ClutterPlace-v0", {"num_objects": 3}, place),
        ("graspenvs/ClutterPickPlace-v0", {"num_objects": 3, "place_objects": 2}, top_down_action(-0.08, -0.15, 0.03)),
    ]:
        env = gym.make(env_id, camera_width=32, camera_height=32, **kwargs)
        try:
            check_observation_space(env.observation_space)
            env_checker.check_reset_return_type(env)
            env_checker.check_reset_seed_determinism(env)
            env_reset_passive_checker(env, seed=0)
            env_step_passive_checker(env, action)
            assert env.action_space.contains(action)
        finally:
            env.close()
