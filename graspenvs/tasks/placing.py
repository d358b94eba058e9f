"""What the place and pick-n-place tasks share: which objects can be held / carry others, the scripted
grasp a place episode starts with, one physical place, and its verdict.

Mixed into :class:`ClutterTableEnv` subclasses (``ClutterPlaceEnv``, ``ClutterPickPlaceEnv``).
"""

from __future__ import annotations

import time

import numpy as np
import sapien
import torch
from scipy.spatial.transform import Rotation

from graspenvs.grasp_primitive import GraspAction, execute_grasp
from graspenvs.grasp_set import JAW_FLIP, frame_from_axes
from graspenvs.held_object import HELD_POSE_SOURCES, HeldPose, estimate_held_pose, privileged_held_pose
from graspenvs.language import make_place_instruction, reference_name
from graspenvs.place_primitive import PlaceOutcome, execute_place, parse_place_action
from graspenvs.relations import RelationVerdict, judge_relation, relation_region
from graspenvs.scene import ClutterScene
from graspenvs.task_info import PlaceFields
from graspenvs.tasks.clutter_base import PARK_QPOS

# Objects that roll (PhysX has no rolling friction, docs/platform.md): never held for a place task and
# never asked to carry another object.
ROLLING_GEOMETRIES = ("ellipsoid", "hull_spheres")
# A hollow tapered shell (the party hat, 20 g) slides up out of a top-down pinch: never held.
HOLD_EXCLUDED_GEOMETRIES = ROLLING_GEOMETRIES + ("frustum",)
HELD_MAX_WIDTH = 0.075       # m: narrower horizontal extent the open Panda hand (0.08) closes across
HELD_MAX_LENGTH = 0.13       # m: longer horizontal extent (longer objects swing into neighbours)
HELD_MAX_ASPECT = 1.35       # height / narrower extent: taller objects topple when set down
SUPPORT_MIN_WIDTH = 0.06     # m: narrower horizontal extent of an object something can rest on/in
SUPPORT_MAX_HEIGHT = 0.14    # m: taller objects (bottles) end in a neck, not a surface
# height / narrower extent: deeper, narrower vessels (cups, mugs, cans) have openings narrower than
# the open Panda hand (~0.09 m across the fingers), so a top-down place into them hits the rim.
SUPPORT_MAX_ASPECT = 1.2
NO_SUPPORT_SHAPES = ("conical", "pyramidal", "dumbbell-shaped", "long")  # pointed, rounded or thin tops
HOLD_TCP_OFFSET = (-0.22, 0.0, 0.30)  # m from view_center (z absolute): where the held object waits


def rolls(spec) -> bool:
    """Whether the object rolls: a rolling procedural geometry, or a YCB model its table marks ``rolls``."""
    return spec.geometry.get("kind") in ROLLING_GEOMETRIES or bool(spec.geometry.get("rolls", False))


def can_hold(spec) -> bool:
    """Whether a catalogue object is one a place episode may start holding (upright, top-down grasp)."""
    w, length = sorted(spec.size[:2])
    return (spec.geometry.get("kind") not in HOLD_EXCLUDED_GEOMETRIES and not rolls(spec) and w <= HELD_MAX_WIDTH
            and length <= HELD_MAX_LENGTH and spec.size[2] <= HELD_MAX_ASPECT * w)


def can_support(spec) -> bool:
    """Whether something can come to rest on/in the object standing upright (in-region references)."""
    return (not rolls(spec) and spec.shape not in NO_SUPPORT_SHAPES
            and min(spec.size[:2]) >= SUPPORT_MIN_WIDTH and spec.size[2] <= SUPPORT_MAX_HEIGHT
            and spec.size[2] <= SUPPORT_MAX_ASPECT * min(spec.size[:2]))


class PlacingMixin:
    """Place-phase state and logic; the host env provides the ClutterTableEnv API."""

    held_pose_source = "camera"  # how a place knows where the held object is (graspenvs.held_object)

    def _set_held_pose_source(self, source: str) -> None:
        if source not in HELD_POSE_SOURCES:
            raise ValueError(f"held_pose must be one of {HELD_POSE_SOURCES}, got {source!r}")
        self.held_pose_source = source

    def _remember_held_model(self, i: int, grasp_position: np.ndarray, pointcloud: dict | None) -> None:
        """Object ``i`` was just grasped at ``grasp_position`` (m) and lifted: keep its points from
        ``pointcloud`` (the last view before the grasp; None: none) and the TCP pose at the grasp
        (the hand's rotation does not change during the straight lift)."""
        tcp = self.agent.tcp.pose
        R = Rotation.from_quat(tcp.q[0].numpy()[[1, 2, 3, 0]]).as_matrix()
        self._held_model = self.points_of(i, pointcloud) if pointcloud is not None else None
        self._grasp_tcp = (R, np.asarray(grasp_position, np.float64))

    def held_pose_estimate(self, held: int, fresh: bool = False) -> HeldPose:
        """Where the held object is now (:mod:`graspenvs.held_object`, source ``held_pose``): from the
        last observation's cloud, or from a new camera capture when ``fresh``."""
        if self.held_pose_source == "privileged":
            return privileged_held_pose(self.object_vertices(held))
        cloud = self.capture_pointcloud() if fresh or self.last_pointcloud is None else self.last_pointcloud
        tcp = self.agent.tcp.pose
        R_now = Rotation.from_quat(tcp.q[0].numpy()[[1, 2, 3, 0]]).as_matrix()
        p_now = tcp.p[0].numpy().astype(np.float64)
        R_grasp, p_grasp = self._grasp_tcp or (R_now, p_now)
        dR = R_now @ R_grasp.T
        return estimate_held_pose(self.points_of(held, cloud), self._held_model, (dR, p_now - dR @ p_grasp))

    def _reset_place(self) -> None:
        self.relation: str = ""
        self.relation_region_name: str = ""
        self.reference_label: str = ""
        self.reference_indices: list[int] = []
        self.place_instruction_text = ""
        self.placed_object = -1
        self._held_model, self._grasp_tcp = None, None
        self.place_outcome: PlaceOutcome | None = None
        self.verdict: RelationVerdict | None = None

    def _set_place_task_from_scene(self, scene: ClutterScene, place_text: str) -> None:
        if scene.relation is None:
            raise ValueError(f"scene {scene.case_id!r} has no relation: it is not a place / pick-n-place case")
        self.relation = scene.relation
        self.relation_region_name = relation_region(scene.relation)
        self.reference_indices = sorted(scene.reference_indices)
        self.reference_label = reference_name(scene.split)(self.specs[self.reference_indices[0]])
        self.place_instruction_text = place_text

    def _sample_place_task(self, candidates: list[int], carried: list[int] | None = None) -> None:
        """Sample the place instruction among the objects ``candidates``. ``carried``: the objects that
        may be in the hand when the place comes (pick-n-place: every acceptable target); an in-region
        relation (the object must come to rest *on* the reference) is asked only when each of them is
        one a place may hold (:func:`can_hold`, as the place task's held object), else only out-region
        ones (set down on the table beside the reference)."""
        specs = [self.specs[i] for i in candidates]
        fits = carried is None or all(can_hold(self.specs[i]) for i in carried)
        ins = make_place_instruction(self._rng, specs, self.split,
                                     in_region_ok=[fits and can_support(s) for s in specs])
        self.relation, self.relation_region_name = ins.relation, ins.region
        self.reference_label = ins.reference_label
        self.reference_indices = sorted(candidates[j] for j in ins.reference_indices)
        self.place_instruction_text = ins.text
        self.place_meta = {"place_template": ins.template}

    # ------------------------------------------------------------------ the scripted grasp
    def _grasp_to_hold(self, i: int) -> None:
        """Stand object ``i`` alone at ``view_center``, grasp it top-down, carry it to the hold pose.

        Raises RuntimeError when the object is not held afterwards (a catalogue object that
        :func:`can_hold` accepts but the hand cannot hold; ``tests/test_place_env.py`` covers them all).
        """
        spec = self.specs[i]
        cx, cy = self.view_center
        self._set_kinematic(i, False)
        self.objects[i].set_pose(sapien.Pose(p=[cx, cy, 0.5 * spec.size[2] + 0.002]))
        self.objects[i].set_linear_velocity(torch.zeros(1, 3))
        self.objects[i].set_angular_velocity(torch.zeros(1, 3))
        self.settle()
        v = self.object_vertices(i)
        centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
        height = float(v[:, 2].max())
        closing = np.array([1.0, 0.0, 0.0]) if spec.size[0] <= spec.size[1] else np.array([0.0, 1.0, 0.0])
        z = max(0.5 * height, height - 0.02)
        grasp = GraspAction(np.array([centre[0], centre[1], z]),
                            frame_from_axes(np.array([0.0, 0.0, -1.0]), closing), float(min(spec.size[:2])))
        # what the cameras see of it, standing alone: the model its in-hand pose is estimated by
        view = self.capture_pointcloud() if self.held_pose_source == "camera" else None
        outcome = execute_grasp(self, grasp)
        if outcome.lifted != i:
            raise RuntimeError(f"the scripted grasp did not hold {spec.id!r} ({outcome.failure_reason or 'other'})")
        self._remember_held_model(i, grasp.position, view)
        hold = np.array([cx + HOLD_TCP_OFFSET[0], cy + HOLD_TCP_OFFSET[1], HOLD_TCP_OFFSET[2]])
        q_hold = self.planner.ik(hold, grasp.rotation, self.agent.robot.get_qpos())
        if q_hold is None:  # the 180° twin that plan_grasp may have used
            q_hold = self.planner.ik(hold, grasp.rotation @ JAW_FLIP, self.agent.robot.get_qpos())
        if q_hold is not None:
            q0 = self.agent.robot.get_qpos()[0, :7].clone()
            for s in np.linspace(0.0, 1.0, 13)[1:]:
                self.control_step(q0 + (q_hold - q0) * float(s), -1.0)
        if i not in self.objects_between_fingers():
            raise RuntimeError(f"{spec.id!r} slipped out of the hand on the way to the hold pose")
        self.held = i

    # ------------------------------------------------------------------ one place
    def _do_place(self, action) -> None:
        """Execute the place of the held object and judge it on the settled scene."""
        place = parse_place_action(action)
        self.executed_action = place.as_action()
        held = self.held
        t0 = time.perf_counter()
        outcome = execute_place(self, held, place)
        self.placed_object = held
        if outcome.failure_reason != "unreachable":  # otherwise the object is still in the hand
            self.held = None
            self._set_robot(PARK_QPOS)
            self.settle()
        refs = {j: self.object_vertices(j) for j in self.reference_indices if j not in self.removed}
        self.verdict = judge_relation(self.relation, self.object_vertices(held), self.contacts_of(held), refs) \
            if refs and outcome.failure_reason != "unreachable" else None
        self.place_outcome = PlaceOutcome(outcome.released, outcome.failure_reason, outcome.released_in_contact,
                                          time.perf_counter() - t0)

    def place_succeeded(self) -> bool:
        """The relation holds on the settled scene and the object was set down, not dropped on the way."""
        return (self.verdict is not None and self.verdict.holds and self.place_outcome is not None
                and self.place_outcome.failure_reason == "")

    def place_fields(self) -> PlaceFields:
        """The place part of ``info`` (:class:`~graspenvs.task_info.PlaceFields`)."""
        o = self.place_outcome
        return {
            "relation": self.relation,
            "relation_region": self.relation_region_name,
            "reference_label": self.reference_label,
            "reference_indices": list(self.reference_indices),
            "held_index": -1 if self.held is None else int(self.held),
            "placed_object": int(self.placed_object),
            "place_failure_reason": "" if o is None else (o.failure_reason or ("" if self.place_succeeded()
                                                                                else "relation")),
            "place_time_s": 0.0 if o is None else float(o.wall_time_s),
            "released_in_contact": bool(o is not None and o.released_in_contact),
            "verdict": None if self.verdict is None else self.verdict.to_info(),
            "place_instruction": self.place_instruction_text,
        }
