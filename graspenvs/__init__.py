"""graspenvs: tabletop-clutter pick / place / pick-n-place environments whose actions are grasps.

``import graspenvs`` registers the gymnasium ids (``graspenvs/ClutterPick-v0``).
"""

import gymnasium as gym

from graspenvs.grasp_set import GraspSet

__all__ = ["GraspSet"]
__version__ = "0.1.0"

if "graspenvs/ClutterPick-v0" not in gym.registry:
    gym.register("graspenvs/ClutterPick-v0", entry_point="graspenvs.gym_env:make_clutter_pick")
