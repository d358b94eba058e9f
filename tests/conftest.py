"""Shared fixtures: one small ClutterPick env per test module (env creation costs a few seconds)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import graspenvs  # noqa: F401  (registers the env ids)
from graspenvs.grasp_set import frame_from_axes, matrix_to_quat_wxyz
from graspenvs.scene import ClutterScene

TOP_DOWN = frame_from_axes(np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]))


def top_down_action(x: float, y: float, z: float, width: float = 0.08) -> np.ndarray:
    """A vertical grasp at (x, y, z) closing along world y."""
    return np.array([x, y, z, *matrix_to_quat_wxyz(TOP_DOWN), width], dtype=np.float32)


def single_object_scene(obj_id: str, xy=(0.05, 0.0)) -> ClutterScene:
    from graspenvs.objects import load_catalogue

    spec = load_catalogue().get(obj_id)
    return ClutterScene(object_ids=[obj_id], poses=[[xy[0], xy[1], spec.size[2] / 2 + 1e-3, 1, 0, 0, 0]],
                        instruction=f"give me the {spec.label}", target_indices=[0])


def assert_info_layout(env, info, layout) -> None:
    """``info`` has exactly the keys of the task's TypedDict (less the wrapper's wall-clock keys), and
    its ``success`` is ManiSkill's ``evaluate()["success"]``."""
    from graspenvs.gym_env import WALL_CLOCK_KEYS

    assert set(info) == set(layout.__annotations__) - WALL_CLOCK_KEYS, set(info) ^ set(layout.__annotations__)
    assert bool(env.unwrapped.evaluate()["success"][0]) == info["success"]


@pytest.fixture(scope="module")
def small_env():
    env = gym.make("graspenvs/ClutterPick-v0", num_objects=6, camera_width=64, camera_height=64)
    yield env
    env.close()


@pytest.fixture(scope="module")
def one_torch_thread():
    """One torch thread: on a shared 2-core machine, 2 threads per process oversubscribe and run ~10× slower."""
    import torch

    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(prev)
