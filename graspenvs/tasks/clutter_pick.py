"""ClutterPick: pick the instructed object out of a settled tabletop pile, one grasp per step.

**Task Description:** A Panda stands behind a table with a pile of ``num_objects`` household objects
(default 15, as in A²) settled near the origin. An A²-style instruction ("give me the red mug",
"get something to drink" ...) names one or several acceptable targets. Each ``step`` executes one
whole grasp primitive (pre-grasp, straight approach, close, lift 12 cm, hold check) for the grasp
pose given as the action. Whatever is lifted — right or wrong — is removed from the scene, as in A².

**Randomizations:** which catalogue objects form the pile (sampled without replacement from the
split), their drop poses (xy in a disc of radius ``pile_radius``, random orientation, dropped a few
at a time from low heights and settled), the instruction template and target. All from the reset
seed; the same seed gives the same settled poses bit for bit. A :class:`ClutterScene` passed as
``options={"scene": ...}`` replaces the sampling (benchmark cases store settled poses).

**Success Conditions:** an acceptable target is lifted ≥ ``HELD_MIN_RISE`` and held between both
fingers after the lift. The episode terminates on success or when no acceptable target is left on
the table; it is truncated after ``max_attempts`` (8) attempts.
"""

from __future__ import annotations

import time
from typing import Any

import torch

from graspenvs.grasp_primitive import GraspOutcome, execute_grasp, parse_grasp_action
from graspenvs.language import make_pick_instruction
from graspenvs.scene import ClutterScene
from graspenvs.tasks.clutter_base import PARK_QPOS, ClutterTableEnv


class ClutterPickEnv(ClutterTableEnv):
    """ManiSkill task behind ``graspenvs/ClutterPick-v0`` (use :func:`gymnasium.make`).

    =================  ===========================================================================
    Action             ``[x, y, z, qw, qx, qy, qz, width]``: TCP pose at closure, world frame,
                       metres, quaternion **wxyz**; TCP +z is the approach axis, +y the closing
                       axis; ``width`` (m) is the opening for the approach, 0 = fully open.
    One step           one grasp primitive (~2 s of simulated time, no rendering in between).
    Observation        fused point cloud of the cameras (``obs_mode="pointcloud"``): world-frame
                       xyz, rgb, segmentation (scene object index, -1 = table/robot/background,
                       privileged), robot qpos, TCP pose, the instruction text.
    Reward             1.0 on the step that lifts an acceptable target, else 0.0.
    Termination        success, or no acceptable target left on the table.
    Truncation         ``max_attempts`` (8) grasp attempts used.
    Info               see :meth:`pick_info`.
    =================  ===========================================================================

    Constructor arguments: see :class:`~graspenvs.tasks.clutter_base.ClutterTableEnv`.

    Version history: v0 — first release.
    """

    max_attempts = 8

    def _init_task_from_scene(self, scene: ClutterScene) -> None:
        self._reset_attempts()
        self.target_indices = sorted(scene.target_indices)
        self.instruction_text = scene.instruction
        self.instruction_meta = dict(scene.meta)

    def _init_task_random(self, on_table: list[int]) -> None:
        self._reset_attempts()
        ins = make_pick_instruction(self._rng, [self.specs[i] for i in on_table])
        self.target_indices = sorted(on_table[j] for j in ins.target_indices)
        self.instruction_text = ins.text
        self.instruction_meta = {"template": ins.template, "keyword": ins.keyword}

    def _reset_attempts(self) -> None:
        self.attempts = 0
        self.lifted_history: list[int] = []
        self.last_outcome: GraspOutcome | None = None
        self.success = False

    # ------------------------------------------------------------------ stepping
    def step(self, action):
        """Execute one grasp attempt; returns ManiSkill-style batched (obs, reward, terminated, truncated, info)."""
        if self.success or self.attempts >= self.max_attempts or not self.targets_remaining():
            raise RuntimeError("the episode is over (success, attempt budget or no target left): call reset()")
        if isinstance(action, torch.Tensor):
            action = action.detach().cpu().numpy()
        self._grasp_step(action)
        obs = self.get_obs()
        info = self.pick_info()
        reward = torch.tensor([1.0 if self.success else 0.0])
        terminated = torch.tensor([self.success or not self.targets_remaining()])
        truncated = torch.tensor([bool(not terminated[0] and self.attempts >= self.max_attempts)])
        return obs, reward, terminated, truncated, info

    def _grasp_step(self, action) -> None:
        """One grasp attempt; a lifted object leaves the scene (:meth:`_on_lifted`)."""
        grasp = parse_grasp_action(action)
        self.executed_action = grasp.as_action()
        t0 = time.perf_counter()
        outcome = execute_grasp(self, grasp)
        self.attempts += 1
        keep_arm = False
        if outcome.lifted >= 0:
            self.lifted_history.append(outcome.lifted)
            keep_arm = self._on_lifted(outcome.lifted)
        if not keep_arm:
            self._set_robot(PARK_QPOS)
        self.settle()
        self._remove_fallen()
        self.last_outcome = GraspOutcome(outcome.lifted, outcome.failure_reason, time.perf_counter() - t0)

    def _on_lifted(self, i: int) -> bool:
        """Object ``i`` was lifted: remove it (A²), mark success if a target. True = keep the arm where it is."""
        self.remove_object(i)
        self.success = i in self.target_indices
        return False

    def task_info(self) -> dict[str, Any]:
        return self.pick_info()

    def targets_remaining(self) -> list[int]:
        return [i for i in self.target_indices if i not in self.removed]

    def pick_info(self) -> dict[str, Any]:
        """Everything the metrics need, as plain Python values.

        Keys: ``success`` (bool), ``attempts`` (int, grasp attempts so far = planning steps),
        ``lifted_object`` (scene index lifted by the last attempt, -1 none), ``lifted_is_target``,
        ``failure_reason`` ("" or one of unreachable / collision / empty / slipped),
        ``attempt_time_s``, ``objects_initial``, ``objects_remaining`` (on the table),
        ``objects_removed`` (lifted out by grasps; objects knocked off the table do not count),
        ``target_indices`` (privileged), ``targets_remaining``, ``object_ids`` (catalogue ids),
        ``instruction``, ``termination`` ("" while running, else success / targets_gone / max_attempts),
        ``executed_action`` (the last step's action as executed: quaternion normalised, width 0 → the
        full opening; None before the first step). Wall-clock times (``attempt_time_s``) are removed by
        the gymnasium wrapper (``GraspEnvWrapper.last_timing``).
        """
        o = self.last_outcome
        lifted = o.lifted if o is not None else -1
        remaining = len(self.objects) - len(self.removed)
        termination = ""
        if self.success:
            termination = "success"
        elif not self.targets_remaining():
            termination = "targets_gone"
        elif self.attempts >= self.max_attempts:
            termination = "max_attempts"
        return {
            "success": bool(self.success),
            "attempts": int(self.attempts),
            "lifted_object": int(lifted),
            "lifted_is_target": bool(lifted in self.target_indices),
            "failure_reason": o.failure_reason if o is not None else "",
            "attempt_time_s": float(o.wall_time_s) if o is not None else 0.0,
            "objects_initial": int(self.objects_initial),
            "objects_remaining": int(remaining),
            "objects_removed": len(self.lifted_history),
            "target_indices": list(self.target_indices),
            "targets_remaining": len(self.targets_remaining()),
            "object_ids": [s.id for s in self.specs],
            "instruction": self.instruction_text,
            "termination": termination,
            "executed_action": self.executed_action,
        }

    def evaluate(self) -> dict:
        return {"success": torch.tensor([bool(getattr(self, "success", False))])}

    def compute_sparse_reward(self, obs, action, info):
        return info["success"].float()

    def _get_obs_extra(self, info: dict):
        return {"tcp_pose": self.agent.tcp.pose.raw_pose}

    # ------------------------------------------------------------------ scene export
    def current_scene(self, case_id: str | None = None) -> ClutterScene:
        """The scene as it is now (objects on the table, settled poses), e.g. to save as a case."""
        keep = [i for i in range(len(self.objects)) if i not in self.removed]
        poses = [self.objects[i].pose.raw_pose[0].tolist() for i in keep]
        targets = [keep.index(i) for i in self.target_indices if i in keep]
        return ClutterScene(object_ids=[self.specs[i].id for i in keep], poses=poses,
                            instruction=self.instruction_text, target_indices=targets,
                            object_set=self.object_set, split=self.split,
                            seed=int(self._episode_seed[0]), case_id=case_id, meta=dict(self.instruction_meta))
