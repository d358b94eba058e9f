"""The clutter-table base shared by the graspenvs tasks: robot, table, cameras, catalogue objects.

It owns what every task needs and no task logic: building catalogue objects as actors, loading a
stored :class:`ClutterScene` or laying out a fresh one (:class:`~graspenvs.tasks.layout.PileLayout`),
removing objects, the 20 Hz control step the primitives stream joint targets through, contact
queries (:class:`~graspenvs.tasks.contacts.ContactQueries`), the segmentation map; and the **task
template**: one ``step`` for every task (the task's primitive, then ManiSkill's ``evaluate()`` →
success / fail → reward and ``terminated``) and one ``info`` layout (:mod:`graspenvs.task_info`).
Tasks subclass it and fill in the hooks.
"""

from __future__ import annotations

import gc
from collections.abc import Collection

import numpy as np
import sapien
import torch
from gymnasium.utils import seeding as gym_seeding
from gymnasium.vector.utils import batch_space
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.envs.utils.observations import sensor_data_to_pointcloud
from mani_skill.sensors.camera import Camera, CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.scene_builder.table import TableSceneBuilder
from mani_skill.utils.structs import Actor

from graspenvs.actors import build_object
from graspenvs.grasp_primitive import pose_action_space
from graspenvs.motion import ArmPlanner, JointDrives
from graspenvs.objects import load_catalogue
from graspenvs.sapien_handles import is_kinematic, set_can_sleep, set_kinematic
from graspenvs.scene import ClutterScene
from graspenvs.sensor_visuals import SENSOR_ROBOT_MODES, SensorRobotCulling
from graspenvs.task_info import Phase, TaskInfo
from graspenvs.tasks.contacts import ContactQueries
from graspenvs.tasks.layout import PileLayout

# Robot joint configurations (7 arm joints + 2 fingers, radians / metres).
# READY: ManiSkill's Panda "rest" keyframe, hand above the pile pointing down; seeds the IK.
READY_QPOS = np.array([0.0, np.pi / 8, 0.0, -5 * np.pi / 8, 0.0, 3 * np.pi / 4, np.pi / 4, 0.04, 0.04])
# Observation points outside this box (world frame, m) are flagged invalid (the wrapper's ``valid``):
# far floor, walls, the sky; the sensor-robot culling keeps every link that can reach into it.
CLOUD_LOW = np.array([-0.50, -0.55, -0.02])
CLOUD_HIGH = np.array([0.40, 0.55, 0.45])
# PARK: arm folded back towards its base, clear of the pile and of falling objects (the cameras still
# see the parked hand and fingers at the edge of the workspace: a few dozen valid points).
PARK_QPOS = np.array([0.0, -0.9, 0.0, -2.9, 0.0, 2.0, np.pi / 4, 0.04, 0.04])
ROBOT_BASE_POSE = sapien.Pose(p=[-0.615, 0.0, 0.0])
# Removed objects wait here as kinematic bodies, far outside the cameras' view (metres).
PARKING_ORIGIN = np.array([0.0, 3.0, 0.5])


_HEAP_FROZEN = False


def freeze_long_lived_heap() -> None:
    """Move what is alive now (imports, torch, the first scene) to gc's permanent generation, once.

    ManiSkill's ``_clear`` runs a full ``gc.collect()`` at every scene rebuild (every reset here) to
    release GPU memory; with torch and ManiSkill loaded that scans ~300 000 objects, 0.1–0.3 s per
    reset on this CPU. Frozen objects are skipped by the collector (``gc.freeze``), so the same call
    then scans only what was created since; scenes are still freed (by reference counting, and by
    the collector for anything newer than the freeze).
    """
    global _HEAP_FROZEN
    if not _HEAP_FROZEN:
        gc.collect()
        gc.freeze()
        _HEAP_FROZEN = True


class ClutterTableEnv(PileLayout, ContactQueries, BaseEnv):
    """A Panda, a table, ``num_cameras`` RGB-D cameras and a pile of catalogue objects.

    Not registered itself: see :class:`graspenvs.tasks.clutter_pick.ClutterPickEnv`.

    Args:
        num_objects: objects in a freshly sampled pile (a stored scene brings its own).
        object_set: catalogue: ``"procedural"`` (offline, default) or ``"ycb"`` (local ManiSkill assets).
        split: ``"seen"`` or ``"unseen"`` objects for fresh piles.
        camera_width, camera_height: resolution of each camera, pixels.
        num_cameras: 2 or 3 cameras looking at the pile (front, left, right).
        sensor_robot: ``"culled"`` (default): while the sensor cameras capture, the robot links that cannot
            reach a valid point are hidden (:mod:`graspenvs.sensor_visuals`; the same valid points, less
            to render); ``"full"``: every link is rendered for them too.
        **kwargs: ManiSkill ``BaseEnv`` arguments (``obs_mode``, ``render_mode``, ``sim_backend``,
            ``render_backend`` ...); ``control_mode`` must stay ``"pd_joint_pos"``.
    """

    SUPPORTED_ROBOTS = ("panda",)
    SUPPORTED_OBS_MODES = ("pointcloud",)
    SUPPORTED_REWARD_MODES = ("sparse", "none")
    _task_ready = False  # True once an episode's task state exists (evaluate() before that: all False)

    # Top-down grasps are IK-feasible for x ≤ 0.15 (all y) and down to x = -0.30 with the base at
    # x = -0.615 (bench/reach_grid.py), so the pile sits a little towards the robot.
    pile_center = (-0.08, 0.0)
    view_center = (-0.08, 0.0)  # where the cameras look (x, y), m
    view_distance = 1.0         # camera distance scale (1 = the pick layout's cameras)

    def __init__(self, *args, robot_uids: str = "panda", num_objects: int = 15, object_set: str = "procedural",
                 split: str = "seen", camera_width: int = 128, camera_height: int = 128,
                 num_cameras: int = 3, sensor_robot: str = "culled", **kwargs):
        if num_objects < 1:
            raise ValueError(f"num_objects must be >= 1, got {num_objects}")
        if num_cameras not in (2, 3):
            raise ValueError(f"num_cameras must be 2 or 3, got {num_cameras}")
        if sensor_robot not in SENSOR_ROBOT_MODES:
            raise ValueError(f"sensor_robot must be one of {SENSOR_ROBOT_MODES}, got {sensor_robot!r}")
        self.sensor_robot = sensor_robot
        self._sensor_culling: SensorRobotCulling | None = None
        obs_mode = kwargs.get("obs_mode", "pointcloud")
        if obs_mode not in self.SUPPORTED_OBS_MODES:
            raise ValueError(f"obs_mode must be one of {self.SUPPORTED_OBS_MODES}, got {obs_mode!r}")
        kwargs["obs_mode"] = obs_mode
        # The primitives stream IK joint targets; the agent never sees controller ticks.
        if kwargs.setdefault("control_mode", "pd_joint_pos") != "pd_joint_pos":
            raise ValueError("graspenvs tasks execute primitives with control_mode='pd_joint_pos'")
        kwargs.setdefault("reward_mode", "sparse")
        if kwargs.get("num_envs", 1) != 1:  # see graspenvs.gym_env.make_vector_env
            raise ValueError("graspenvs tasks run one scene per env on the CPU backend; use a vector "
                             "env of processes for parallelism (gym.make_vec(env_id, num_envs=N))")
        self.catalogue = load_catalogue(object_set)
        self.split_specs = self.catalogue.split(split)
        if num_objects > len(self.split_specs):
            raise ValueError(f"num_objects={num_objects} but split {split!r} of object set {object_set!r} "
                             f"has only {len(self.split_specs)} objects")
        self.object_set, self.split, self.num_objects = object_set, split, num_objects
        self.camera_width, self.camera_height, self.num_cameras = camera_width, camera_height, num_cameras
        self.objects: list[Actor] = []
        self.specs: list = []
        self.control_steps = 0  # 20 Hz control steps executed by primitives since construction
        self._scene_options: ClutterScene | None = None
        super().__init__(*args, robot_uids=robot_uids, reconfiguration_freq=1, **kwargs)
        freeze_long_lived_heap()
        # Honest spaces for this batched (num_envs = 1) ManiSkill-level env: its step takes a pose
        # action, not the joint targets of the controller the primitives drive. (Its observation space
        # is ManiSkill's, built from get_obs, which leaves out the empty sensor_data dict.)
        self.single_action_space = pose_action_space()
        self.action_space = batch_space(self.single_action_space, n=1)

    # ------------------------------------------------------------------ ManiSkill configuration
    @property
    def _default_sensor_configs(self):
        cx, cy = self.view_center
        d = self.view_distance
        eyes = [[cx + 0.45 * d, cy, 0.55 * d], [cx - 0.05, cy + 0.5 * d, 0.55 * d],
                [cx - 0.05, cy - 0.5 * d, 0.55 * d]][: self.num_cameras]
        target = [cx, cy, 0.03]
        return [CameraConfig(f"cam{i}", sapien_utils.look_at(eye, target), self.camera_width,
                             self.camera_height, fov=0.9, near=0.05, far=1.5) for i, eye in enumerate(eyes)]

    @property
    def _default_human_render_camera_configs(self):
        cx, cy = self.view_center
        d = self.view_distance
        # Front-left, ~0.7 m from the pile: the pile fills most of the frame, the robot base shows at the edge.
        return CameraConfig("render_camera", sapien_utils.look_at([cx + 0.38 * d, cy + 0.42 * d, 0.42 * d],
                                                                  [cx, cy, 0.02]),
                            512, 512, fov=0.9, near=0.01, far=10)

    def _load_agent(self, options: dict):
        super()._load_agent(options, ROBOT_BASE_POSE)
        self._sensor_culling = None  # built at the first capture of this scene, once its cameras exist

    def _get_obs_sensor_data(self, apply_texture_transforms: bool = True) -> dict:
        """ManiSkill's sensor capture; with ``sensor_robot="culled"`` the robot links no sensor camera can see
        are hidden while it runs (:class:`~graspenvs.sensor_visuals.SensorRobotCulling`)."""
        # (with shadows, a hidden link's shadow could fall on a valid point: render every link then)
        if self.sensor_robot == "full" or self.enable_shadow or not self.scene.can_render():
            return super()._get_obs_sensor_data(apply_texture_transforms)
        if self._sensor_culling is None:
            cameras = [s for s in self._sensors.values() if isinstance(s, Camera)]
            self._sensor_culling = SensorRobotCulling(self.agent.robot.links, cameras, CLOUD_LOW, CLOUD_HIGH)
        with self._sensor_culling.hidden_out_of_sight():
            return super()._get_obs_sensor_data(apply_texture_transforms)

    def _load_scene(self, options: dict):
        self.table_scene = TableSceneBuilder(self, robot_init_qpos_noise=0.0)
        self.table_scene.build()
        scene = options.get("scene")
        if isinstance(scene, dict):
            scene = ClutterScene.from_dict(scene)
        if scene is not None and not isinstance(scene, ClutterScene):
            raise TypeError(f'options["scene"] must be a ClutterScene or its dict, got {type(scene).__name__}')
        self._rng = np.random.default_rng(int(self._episode_seed[0]))
        if scene is not None:
            if scene.object_set != self.object_set:
                raise ValueError(f"scene uses object set {scene.object_set!r}, env was made with {self.object_set!r}")
            self.specs = [self.catalogue.get(i) for i in scene.object_ids]
        else:
            self.specs = self._sample_specs()
        self._scene_options = scene
        self.objects = [build_object(self.scene, spec, f"obj{i}_{spec.id}", self._parking_pose(i))
                        for i, spec in enumerate(self.specs)]
        self._seg_to_index = {int(o.per_scene_id[0]): i for i, o in enumerate(self.objects)}

    def _after_reconfigure(self, options):
        super()._after_reconfigure(options)
        self.planner = ArmPlanner.for_agent(self.agent)
        self.ready_qpos = torch.as_tensor(READY_QPOS, dtype=torch.float32)[None]
        self._index_contact_entities()
        self._drives = JointDrives.for_agent(self.agent)

    def _sample_specs(self) -> list:
        """The catalogue objects of a fresh scene (scene object index = list index)."""
        idx = self._rng.choice(len(self.split_specs), size=self.num_objects, replace=False)
        return [self.split_specs[i] for i in sorted(idx)]

    # ------------------------------------------------------------------ episode life cycle
    def reset(self, seed: int | None = None, options: dict | None = None):
        """ManiSkill reset (rebuilds the scene from ``seed`` / ``options["scene"]``).

        Also seeds gymnasium's ``np_random`` the way ``gym.Env.reset`` would; ManiSkill does not.
        """
        if seed is not None or self._np_random is None:
            first = seed[0] if isinstance(seed, (list, tuple, np.ndarray)) else seed
            self._np_random, self._np_random_seed = gym_seeding.np_random(None if first is None else int(first))
        return super().reset(seed=seed, options=options)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        self.table_scene.initialize(env_idx)
        self._set_robot(PARK_QPOS)
        for i in range(len(self.objects)):
            self._set_kinematic(i, True)
        self._task_ready = False
        self.removed: set[int] = set()
        self.held = None  # scene object index held in the hand (place tasks)
        self.executed_action: list[float] | None = None  # the last step's action as executed
        self.attempts = 0  # planning steps (see TaskInfo)
        self.lifted_history: list[int] = []  # objects lifted out by grasps, in order
        scene = self._scene_options
        self._prepare_episode(scene)
        if scene is not None:
            for i, pose in enumerate(scene.poses):
                if i == self.held:
                    continue
                self._set_kinematic(i, False)
                self.objects[i].set_pose(sapien.Pose(p=pose[:3], q=pose[3:]))
            self.settle()
            self._init_task_from_scene(scene)
        else:
            self._layout([i for i in range(len(self.objects)) if i != self.held])
            self._remove_fallen()
            self._init_task_random(self.on_table())
        self.objects_initial = len(self.on_table())
        if self.held is None:
            self._set_robot(PARK_QPOS)
        self._task_ready = True

    def on_table(self) -> list[int]:
        """Scene object indices on the table: neither removed nor held."""
        return [i for i in range(len(self.objects)) if i not in self.removed and i != self.held]

    def _prepare_episode(self, scene: ClutterScene | None) -> None:
        """Task hook, before the objects are laid out (e.g. grasp the object a place task starts with)."""

    def _layout(self, indices: list[int]) -> None:
        """Task hook: put the objects ``indices`` on the table (default: one settled pile)."""
        self._drop_pile(indices)

    def _init_task_from_scene(self, scene: ClutterScene) -> None:
        """Task hook: take the instruction / targets from a stored scene."""
        raise NotImplementedError

    def _init_task_random(self, on_table: list[int]) -> None:
        """Task hook: sample the instruction / targets among the scene objects ``on_table``."""
        raise NotImplementedError

    # ------------------------------------------------------------------ the task template
    def step(self, action):
        """One primitive, judged: returns ManiSkill-style batched (obs, reward, terminated, truncated, info).

        ManiSkill's ``BaseEnv.step`` runs it: :meth:`_step_action` executes the task's primitive
        (:meth:`_execute_action`) instead of one controller tick, :meth:`evaluate` gives success / fail
        (→ ``terminated``, and the sparse reward = success), then ``truncated`` is set when the
        attempt budget is used up (:meth:`_budget_used`). ``info`` is the plain-Python
        :meth:`task_info`, not ManiSkill's tensors. Stepping a finished episode raises RuntimeError.
        """
        if self.episode_over():
            raise RuntimeError(f"the episode is over ({self._termination(*self._judge())}): call reset()")
        obs, reward, terminated, _, _ = super().step(action)
        truncated = torch.tensor([bool(not terminated[0] and self._budget_used())])
        return obs, reward, terminated, truncated, self.task_info()

    def _step_action(self, action):
        """``BaseEnv.step`` hook: the whole primitive of the task (numpy action, see the task's docs)."""
        if isinstance(action, torch.Tensor):
            action = action.detach().cpu().numpy()
        self._execute_action(np.asarray(action))
        return action

    def evaluate(self) -> dict[str, torch.Tensor]:
        """ManiSkill's success / fail of the episode so far (batched bools), from :meth:`_judge`."""
        success, fail = self._judge() if self._task_ready else (False, False)
        return {"success": torch.tensor([success]), "fail": torch.tensor([fail])}

    def compute_sparse_reward(self, obs, action, info):
        """1.0 on the step that reaches the goal (and after it), else 0.0."""
        return info["success"].float()

    def _get_obs_extra(self, info: dict):
        return {"tcp_pose": self.agent.tcp.pose.raw_pose}

    def episode_over(self) -> bool:
        """True once the goal is reached, it can no longer be, or the attempt budget is used."""
        success, fail = self._judge()
        return success or fail or self._budget_used()

    def task_info(self) -> TaskInfo:
        """The task's ``info`` (plain Python; the layout of :mod:`graspenvs.task_info`): the keys
        of :class:`~graspenvs.task_info.TaskInfo` and the task's own groups (:meth:`_task_fields`)."""
        success, fail = self._judge()
        over = success or fail or self._budget_used()
        info: TaskInfo = {
            "success": bool(success),
            "attempts": int(self.attempts),
            "grasp_attempts": int(self._grasp_attempts()),
            "phase": "done" if over else self._next_phase(),
            "objects_initial": int(self.objects_initial),
            "objects_removed": len(self.lifted_history),
            "object_ids": [s.id for s in self.specs],
            "instruction": self.instruction_text,
            "termination": self._termination(success, fail) if over else "",
            "executed_action": self.executed_action,
        }
        info.update(self._task_fields())  # type: ignore[typeddict-item]
        return info

    def current_scene(self, case_id: str | None = None) -> ClutterScene:
        """The scene as it is now (:meth:`_scene_objects` with their settled poses, the task's
        instruction and indices renumbered to match), e.g. to save as a benchmark case."""
        keep = self._scene_objects()
        new = {old: k for k, old in enumerate(keep)}
        return ClutterScene(object_ids=[self.specs[i].id for i in keep],
                            poses=[self.objects[i].pose.raw_pose[0].tolist() for i in keep],
                            instruction=self.instruction_text, object_set=self.object_set, split=self.split,
                            seed=int(self._episode_seed[0]), case_id=case_id, **self._scene_fields(new))

    # task hooks of the template
    def _execute_action(self, action: np.ndarray) -> None:
        """Run the primitive for ``action`` (Box(8), validated by the task) and update the task state."""
        raise NotImplementedError

    def _judge(self) -> tuple[bool, bool]:
        """(success, fail) of the episode so far; fail = the goal can no longer be reached."""
        raise NotImplementedError

    def _budget_used(self) -> bool:
        """True when no further attempt is allowed (→ ``truncated``); default: no budget."""
        return False

    def _next_phase(self) -> Phase:
        """What the next step executes while the episode runs."""
        raise NotImplementedError

    def _grasp_attempts(self) -> int:
        """Grasp primitives executed so far."""
        raise NotImplementedError

    def _termination(self, success: bool, fail: bool) -> str:
        """Why a finished episode ended (``info["termination"]``)."""
        raise NotImplementedError

    def _task_fields(self) -> dict:
        """The task's field groups of ``info`` (:mod:`graspenvs.task_info`)."""
        raise NotImplementedError

    def _scene_objects(self) -> list[int]:
        """The objects :meth:`current_scene` exports (default: those on the table)."""
        return self.on_table()

    def _scene_fields(self, new: dict[int, int]) -> dict:
        """The task's :class:`ClutterScene` fields (targets, relation ...), ``new`` = old → exported index."""
        raise NotImplementedError

    def get_obs(self, info: dict | None = None, **kwargs):
        """ManiSkill's observation less its empty ``sensor_data`` dict (the point cloud replaces it).

        The observation's point cloud is kept (:attr:`last_pointcloud`): the place tasks see the held
        object in it (:mod:`graspenvs.held_object`)."""
        obs = super().get_obs(info, **kwargs)
        if isinstance(obs, dict) and obs.get("sensor_data") == {}:
            del obs["sensor_data"]
        if isinstance(obs, dict) and "pointcloud" in obs:
            self.last_pointcloud = obs["pointcloud"]
        return obs

    last_pointcloud: dict | None = None  # ManiSkill's batched point cloud of the last observation

    def capture_pointcloud(self) -> dict:
        """A fresh camera capture now, as ManiSkill's batched point cloud (``xyzw``, ``rgb``,
        ``segmentation``); ~40–90 ms on a CPU. Physics is not touched."""
        return sensor_data_to_pointcloud(self._get_obs_with_sensor_data({}), self._sensors)["pointcloud"]

    def points_of(self, i: int | Collection[int], pointcloud: dict) -> np.ndarray:
        """(N, 3) world-frame points (m) of scene object ``i``, or of all the objects in ``i``, in
        ``pointcloud`` (by its segmentation; in the cloud's order)."""
        xyzw = pointcloud["xyzw"][0].cpu().numpy()
        seg = self.segmentation_to_index(pointcloud["segmentation"][0, :, 0].cpu().numpy())
        mine = seg == i if isinstance(i, (int, np.integer)) else np.isin(seg, list(i))
        return xyzw[mine & (xyzw[:, 3] > 0), :3].astype(np.float64)

    def control_step(self, arm_qpos, gripper: float) -> None:
        """One 20 Hz control step: joint targets for the 7 arm joints (rad) + a normalised gripper action.

        The targets go straight onto the articulation's PhysX drives (:class:`JointDrives`), then
        ``_sim_steps_per_control`` bare physics steps run. This is what ManiSkill's ``pd_joint_pos``
        controller does with a non-interpolating arm and the mimic gripper (same targets, same
        float32 rounding, same drives), without its batched-torch bookkeeping around every step.
        """
        self._drives.set_targets(arm_qpos, gripper)
        step = self.scene.px.step
        for _ in range(self._sim_steps_per_control):
            step()
        self.control_steps += 1

    def tcp_position(self) -> np.ndarray:
        return self.agent.tcp.pose.p[0].numpy().astype(np.float64)

    def finger_gap(self) -> float:
        """Current finger opening (m)."""
        return float(self.agent.robot.get_qpos()[0, 7:9].sum())

    def object_heights(self) -> np.ndarray:
        return np.array([float(o.pose.p[0, 2]) for o in self.objects])

    def object_vertices(self, i: int) -> np.ndarray:
        """World-frame vertices (M, 3), m, of scene object ``i``'s collision shapes."""
        return np.asarray(self.objects[i].get_first_collision_mesh(to_world_frame=True).vertices)

    def _set_robot(self, qpos: np.ndarray) -> None:
        q = torch.as_tensor(qpos, dtype=torch.float32)[None]
        self.agent.robot.set_qpos(q)
        self.agent.robot.set_qvel(torch.zeros_like(q))
        self.agent.controller.reset()
        self.agent.controller.controllers["arm"].set_drive_targets(q[:, :7])
        self.agent.controller.controllers["gripper"].set_drive_targets(q[:, 7:9])

    def _parking_pose(self, i: int) -> sapien.Pose:
        return sapien.Pose(p=(PARKING_ORIGIN + [0.3 * i, 0.0, 0.0]).tolist())

    @property
    def held(self) -> int | None:
        """Scene object index held in the hand (place tasks), or None. A held object is kept awake
        (:func:`~graspenvs.sapien_handles.set_can_sleep`): asleep in the still hand, it was woken by the
        carry's first step with its contacts rebuilt, and some grips let go then."""
        return self._held

    @held.setter
    def held(self, i: int | None) -> None:
        old = getattr(self, "_held", None)
        if old is not None and old != i and old < len(self.objects):
            set_can_sleep(self.objects[old], True)
        if i is not None:
            set_can_sleep(self.objects[i], False)
        self._held = i

    def _set_kinematic(self, i: int, kinematic: bool) -> None:
        set_kinematic(self.objects[i], kinematic)

    def _is_parked(self, i: int) -> bool:
        return is_kinematic(self.objects[i])

    def remove_object(self, i: int) -> None:
        """Take scene object ``i`` out of the scene (A² drops it outside the workspace)."""
        self.objects[i].set_pose(self._parking_pose(i))
        self._set_kinematic(i, True)
        self.removed.add(i)

    def segmentation_to_index(self, seg: np.ndarray) -> np.ndarray:
        """Map ManiSkill per-scene segmentation ids to scene object indices (-1 elsewhere)."""
        lut = np.full(int(max(self._seg_to_index, default=0)) + 2, -1, dtype=np.int64)
        for sid, i in self._seg_to_index.items():
            lut[sid] = i
        seg = np.asarray(seg, dtype=np.int64)
        out = np.full(seg.shape, -1, dtype=np.int64)
        ok = (seg >= 0) & (seg < len(lut))
        out[ok] = lut[seg[ok]]
        return out
