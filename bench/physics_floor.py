"""The physics floor of a primitive: the same PhysX steps with the same drive targets, nothing else.

A primitive's wall time includes IK planning, setting joint targets, contact queries and checks
around the PhysX steps it runs. Its floor is those PhysX steps alone. :class:`ControlRecorder` logs
the joint targets of every 20 Hz control step a primitive runs (it wraps ``env.control_step``, which
every primitive streams through); :func:`replay_physics` puts the env back in the primitive's start
state, sets the same targets on the PhysX drives and times only the ``px.step()`` calls.

Replaying from a restored state is not bit-identical to the original run (PhysX keeps contact
caches across steps), but it is the same motion through the same clutter, so the step cost is the
same. Stepping a *static* scene instead (the old floor of these benches) is ~20× cheaper than
stepping one that a moving arm wakes up, and makes every primitive look slow.

Used by ``bench_grasp_primitive.py`` and ``bench_place_primitive.py``; works with any revision of
the package that has ``control_step(arm_qpos, gripper)`` (see ``compare_revisions.py``).
"""

from __future__ import annotations

import time

import numpy as np
import torch
from mani_skill.utils.gym_utils import clip_and_scale_action


class ControlRecorder:
    """Context manager: ``with ControlRecorder(base) as rec: execute_grasp(base, g)``; ``rec.targets``."""

    def __init__(self, base):
        self.base = base
        self.targets: list[tuple[list[float], float]] = []

    def __enter__(self):
        inner = self.base.control_step

        def recording(arm_qpos, gripper):
            self.targets.append((torch.as_tensor(arm_qpos).reshape(-1).float().tolist(), float(gripper)))
            inner(arm_qpos, gripper)

        self.base.control_step = recording
        return self

    def __exit__(self, *exc) -> None:
        del self.base.control_step  # back to the class's method


def replay_physics(base, start_state: dict, targets: list[tuple[list[float], float]]) -> float:
    """Restore ``start_state`` (``get_state_dict``), replay ``targets``; seconds spent in ``px.step``."""
    base.set_state_dict(start_state)
    ctrl = base.agent.controller.controllers
    arm = [j._objs[0] for j in ctrl["arm"].joints]
    fingers = [j._objs[0] for j in ctrl["gripper"].joints]
    low, high = ctrl["gripper"].action_space_low, ctrl["gripper"].action_space_high
    px, n = base.scene.px, base._sim_steps_per_control
    total = 0.0
    for q, g in targets:
        for joint, x in zip(arm, q):
            joint.set_drive_target(x)
        f = float(clip_and_scale_action(torch.tensor([[g]], dtype=torch.float32), low, high)[0, 0])
        for joint in fingers:
            joint.set_drive_target(f)
        t0 = time.perf_counter()
        for _ in range(n):
            px.step()
        total += time.perf_counter() - t0
    return total


def summary(name: str, values: list[float]) -> str:
    return f"{name}: median {np.median(values):.4f} s  p90 {np.percentile(values, 90):.4f} s"
