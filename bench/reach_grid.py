"""Where top-down grasps are kinematically feasible: the grid behind the pile placement.

For grasp positions on a 5 cm grid over x, y ∈ [-0.30, 0.30] m at z = 0.02 m and three yaws, prints
whether the whole grasp path (pre-grasp, approach, lift) has an IK solution from the ready pose.
Run: ``.venv/bin/python bench/reach_grid.py``
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import graspenvs  # noqa: F401
from graspenvs.grasp_primitive import GraspAction, plan_grasp
from graspenvs.grasp_set import frame_from_axes


def main() -> None:
    env = gym.make("graspenvs/ClutterPick-v0", num_objects=1, camera_width=32, camera_height=32)
    env.reset(seed=0)
    base = env.unwrapped
    grid = np.round(np.arange(-0.30, 0.301, 0.05), 2)
    for yaw_deg in (0, 45, 90):
        yaw = np.deg2rad(yaw_deg)
        R = frame_from_axes(np.array([0.0, 0.0, -1.0]), np.array([np.cos(yaw), np.sin(yaw), 0.0]))
        print(f"yaw {yaw_deg}°  (rows x, columns y, metres; 'ok' = reachable)")
        print("       " + " ".join(f"{y:5.2f}" for y in grid))
        for x in grid:
            row = ["  ok " if plan_grasp(base.planner, GraspAction(np.array([x, y, 0.02]), R, 0.08),
                                         base.ready_qpos) is not None else "  .  " for y in grid]
            print(f"{x:6.2f} " + " ".join(row))
    env.close()


if __name__ == "__main__":
    main()
