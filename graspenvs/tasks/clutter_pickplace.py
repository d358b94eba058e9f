"""ClutterPickPlace: pick the instructed object out of a pile, then place it relative to another.

**Task Description:** two zones on the table, as in A²: a grasp zone with a settled pile of
``num_objects`` objects (default 15) and a place zone with ``place_objects`` (default 8) standing
apart. The instruction joins a pick and a place instruction ("give me the red mug and put it next
to the white bowl"). While no target is held, each ``step`` is one grasp attempt exactly as in
ClutterPick (≤ ``max_attempts`` = 8; a lifted wrong object is removed). When a target is lifted it
stays in the hand and the next ``step`` is the place (:mod:`graspenvs.place_primitive`), judged on
the settled scene like ClutterPlace.

**Randomizations:** the objects of both zones (disjoint, from the split), the pile drop, the place
zone layout, both instructions — all from the reset seed; or a stored :class:`ClutterScene`. The
place relation is in-region (on / in / to ...) only when every acceptable target is an object a place
can set down upright (``placing.can_hold``, as the place task's held object); otherwise out-region.

**Success Conditions:** an acceptable target was grasped AND the place relation holds after
settling. Planning steps = grasp attempts (the place is not counted), per A².
"""

from __future__ import annotations

import numpy as np

from graspenvs.grasp_primitive import GraspOutcome
from graspenvs.language import join_pickplace_instruction, make_pick_instruction
from graspenvs.objects import load_catalogue
from graspenvs.relations import OFF_TABLE_Z
from graspenvs.scene import ClutterScene
from graspenvs.task_info import Phase
from graspenvs.tasks.clutter_base import PARK_QPOS
from graspenvs.tasks.clutter_pick import ClutterPickEnv
from graspenvs.tasks.placing import PlacingMixin, can_support


class ClutterPickPlaceEnv(PlacingMixin, ClutterPickEnv):
    """ManiSkill task behind ``graspenvs/ClutterPickPlace-v0`` (use :func:`gymnasium.make`).

    =================  ===========================================================================
    Action             grasp phase: a grasp pose as in ClutterPick; place phase: a place pose for
                       the held object as in ClutterPlace (both ``Box(8)``); ``info["phase"]``
                       says which the next step is.
    One step           one grasp primitive, or the one place primitive.
    Observation        as ClutterPick (cameras see both zones).
    Reward             1.0 on the step that completes a successful place, else 0.0.
    Termination        after the place; or no acceptable target left before one was grasped.
    Truncation         ``max_attempts`` (8) grasp attempts without grasping a target.
    Info               :class:`graspenvs.task_info.PickPlaceInfo` (``termination``: success /
                       place_failed / targets_gone / max_attempts).
    =================  ===========================================================================

    Scene object indices ``0 .. n_grasp_zone - 1`` are the grasp zone, the rest the place zone.
    ``held_pose``: how the place knows where the held object is in the hand (``"camera"``, default, or
    ``"privileged"``; :mod:`graspenvs.held_object`).

    Version history: v0 — first release.
    """

    grasp_zone_center = (-0.08, -0.15)
    place_zone_center = (-0.08, 0.20)
    place_zone_radius = 0.11
    zone_max_dist = 0.25       # m: objects farther from their zone's centre are re-dropped / removed
    # (x_min, y_min, x_max, y_max), m: the grasp zone as the task states it (info["grasp_region"]);
    # grasp proposers are given only the points inside it, the place zone lies beyond y_max.
    grasp_region = (-0.40, -0.40, 0.25, 0.0)
    # the place zone as the task states it (info["place_region"]): place candidates are made for the
    # objects whose centre lies in it, and clear every object (grasp_models.place_proposer)
    place_region = (-0.40, 0.01, 0.25, 0.45)
    view_center = (-0.08, 0.02)
    view_distance = 1.25

    def __init__(self, *args, num_objects: int = 15, place_objects: int = 8, held_pose: str = "camera", **kwargs):
        self._set_held_pose_source(held_pose)
        if place_objects < 1:
            raise ValueError(f"place_objects must be >= 1, got {place_objects}")
        self.place_objects = place_objects
        split = kwargs.get("split", "seen")
        available = len(load_catalogue(kwargs.get("object_set", "procedural")).split(split))
        if num_objects + place_objects > available:  # checked before the constructor's first reset samples
            raise ValueError(f"num_objects={num_objects} + place_objects={place_objects} but split {split!r} has "
                             f"only {available} objects (the unseen benchmark uses 10 + 8)")
        super().__init__(*args, num_objects=num_objects, **kwargs)

    def _sample_specs(self) -> list:
        """Disjoint objects for the two zones; the place zone always has one object that can carry
        another (so in-region relations are possible, as often as out-region ones)."""
        supports = [k for k, s in enumerate(self.split_specs) if can_support(s)]
        support = supports[int(self._rng.integers(len(supports)))]
        rest = [k for k in range(len(self.split_specs)) if k != support]
        idx = [int(rest[j]) for j in self._rng.choice(len(rest), size=self.num_objects + self.place_objects - 1,
                                                      replace=False)]
        grasp, place = sorted(idx[: self.num_objects]), sorted(idx[self.num_objects:] + [support])
        return [self.split_specs[i] for i in grasp] + [self.split_specs[i] for i in place]

    def _prepare_episode(self, scene: ClutterScene | None) -> None:
        self._reset_place()
        self.picked = self.placed = False
        self.n_grasp_zone = self.num_objects if scene is None else int(scene.meta["grasp_zone_objects"])

    def _layout(self, indices: list[int]) -> None:
        self._scatter([i for i in indices if i >= self.n_grasp_zone], self.place_zone_center, self.place_zone_radius)
        self._drop_pile([i for i in indices if i < self.n_grasp_zone], self.grasp_zone_center)

    def _outside_pile(self) -> list[int]:
        """Objects off the table, too far from their zone, or across the line between the zones."""
        out = []
        y_line = self.grasp_region[3]
        for i in self.on_table():
            grasp_zone = i < self.n_grasp_zone
            c = np.asarray(self.grasp_zone_center if grasp_zone else self.place_zone_center)
            p = self.objects[i].pose.p[0].numpy()
            crossed = p[1] > y_line if grasp_zone else p[1] < y_line + 0.02
            if p[2] < OFF_TABLE_Z or crossed or np.linalg.norm(p[:2] - c) > self.zone_max_dist:
                out.append(i)
        return out

    def _init_task_from_scene(self, scene: ClutterScene) -> None:
        super()._init_task_from_scene(scene)
        self.pick_instruction_text = scene.meta["pick_instruction"]
        self._set_place_task_from_scene(scene, scene.meta["place_instruction"])

    def _init_task_random(self, on_table: list[int]) -> None:
        grasp = [i for i in on_table if i < self.n_grasp_zone]
        self._reset_pick_outcome()
        ins = make_pick_instruction(self._rng, [self.specs[i] for i in grasp])
        self.target_indices = sorted(grasp[j] for j in ins.target_indices)
        self._sample_place_task([i for i in on_table if i >= self.n_grasp_zone], carried=self.target_indices)
        self.pick_instruction_text = ins.text
        self.instruction_text = join_pickplace_instruction(ins.text, self.place_instruction_text)
        self.instruction_meta = {"template": ins.template, "keyword": ins.keyword, **self.place_meta}

    def _on_lifted(self, i: int) -> bool:
        if i in self.target_indices:  # keep it in the hand for the place
            self.held, self.picked = i, True
            # the observation the grasp was chosen on saw it in the pile: the model of its in-hand pose
            self._remember_held_model(i, np.asarray(self.executed_action[:3]), self.last_pointcloud)
            return True
        self.remove_object(i)
        return False

    def _grasp_step(self, action) -> None:
        """One grasp attempt (as in ClutterPick); a target that slips out of the hand while the scene
        settles after the lift was not grasped after all: the attempt is a "slipped" failure, the object
        stays where it fell, and the grasp loop goes on."""
        super()._grasp_step(action)
        i = self.held
        if i is None or i in self.objects_between_fingers():
            return
        self.held, self.picked = None, False
        self._held_model = self._grasp_tcp = None
        self.lifted_history.remove(i)
        self._set_robot(PARK_QPOS)
        self.settle()
        self._remove_fallen()
        self.last_outcome = GraspOutcome(-1, "slipped", self.last_outcome.wall_time_s)

    # ------------------------------------------------------------------ template hooks
    def _execute_action(self, action: np.ndarray) -> None:
        if self.picked:
            self._do_place(action)
            self.placed = True
            self.success = self.place_succeeded()
        else:
            self._grasp_step(action)

    def _judge(self) -> tuple[bool, bool]:
        success = self.placed and self.success
        return success, (self.placed and not success) or (not self.picked and not self.targets_remaining())

    def _budget_used(self) -> bool:
        return not self.picked and self.attempts >= self.max_attempts

    def _next_phase(self) -> Phase:
        return "place" if self.picked else "grasp"

    def _termination(self, success: bool, fail: bool) -> str:
        if self.placed:
            return "success" if success else "place_failed"
        return "targets_gone" if fail else "max_attempts"

    def _task_fields(self) -> dict:
        """:class:`~graspenvs.task_info.PickPlaceInfo`'s groups: grasp, place, and ``grasp_region``,
        ``place_region``, ``picked``, ``pick_instruction``."""
        return {**self.grasp_fields(), **self.place_fields(), "grasp_region": list(self.grasp_region),
                "place_region": list(self.place_region),
                "picked": bool(self.picked), "pick_instruction": self.pick_instruction_text}

    def _scene_fields(self, new: dict[int, int]) -> dict:
        return {"target_indices": [new[i] for i in self.target_indices if i in new],
                "meta": {**self.instruction_meta, "pick_instruction": self.pick_instruction_text,
                         "place_instruction": self.place_instruction_text,
                         "grasp_zone_objects": sum(1 for i in new if i < self.n_grasp_zone)},
                "relation": self.relation,
                "reference_indices": [new[i] for i in self.reference_indices if i in new]}
