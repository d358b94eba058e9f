"""The one place graspenvs reaches through ManiSkill's structs to the SAPIEN objects of its one scene.

ManiSkill 3 wraps every SAPIEN object in a batched struct (``Actor``, ``Link``, ``ArticulationJoint``)
that holds one SAPIEN object per parallel scene in a list, ``_objs`` (and, for actors and links, the
PhysX rigid bodies in ``_bodies``). It has no public accessor for "the SAPIEN object of scene 0" — its
own code reads these lists, and the struct's ``kinematic`` property is commented out
(``mani_skill/utils/structs/base.py``, mani-skill 3.0) — so contact queries (which compare PhysX
entities), the joint drives and the kinematic switch take them here. graspenvs tasks hold exactly one
scene (CPU backend, ``num_envs=1``), so index 0 is the whole truth. A ManiSkill upgrade that renames
these fields breaks this module only.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import sapien

__all__ = ["capped_depenetration", "entity", "is_kinematic", "rigid_bodies", "scene_object", "set_can_sleep", "set_kinematic"]


def scene_object(struct: Any) -> Any:
    """The SAPIEN object behind a ManiSkill struct in the only scene: an ``Actor``'s ``sapien.Entity``,
    a ``Link``'s ``PhysxArticulationLinkComponent``, an ``ArticulationJoint``'s ``PhysxArticulationJoint``."""
    return struct._objs[0]


def entity(struct: Any) -> sapien.Entity:
    """The ``sapien.Entity`` of an ``Actor`` or ``Link`` (what PhysX contacts report as ``body.entity``)."""
    obj = scene_object(struct)
    return obj if isinstance(obj, sapien.Entity) else obj.entity


def rigid_bodies(actor: Any) -> list:
    """The PhysX rigid-body components of an ``Actor`` (one per scene: here one)."""
    return list(actor._bodies)


def set_kinematic(actor: Any, kinematic: bool) -> None:
    """Make an actor kinematic (unmoved by physics, e.g. parked out of view) or dynamic again."""
    for body in rigid_bodies(actor):
        body.kinematic = kinematic


def set_can_sleep(actor: Any, can_sleep: bool) -> None:
    """Let PhysX put an actor to sleep when it is nearly still (the default threshold of new bodies),
    or wake it and keep it awake (threshold 0).

    An object held still between the fingers falls asleep within a second; asleep it is frozen where it
    is, and the next arm motion wakes it with its contacts rebuilt — some grips that held it through the
    lift then let go at once, grips that hold it when it stays awake (docs/platform.md, "Sleeping
    objects in the hand").
    """
    threshold = sapien.physx.get_body_config().sleep_threshold if can_sleep else 0.0
    for body in rigid_bodies(actor):
        body.sleep_threshold = threshold
        if not can_sleep:
            body.wake_up()


def is_kinematic(actor: Any) -> bool:
    return bool(rigid_bodies(actor)[0].kinematic)


@contextlib.contextmanager
def capped_depenetration(actor: Any, speed: float) -> Iterator[None]:
    """Within the block, PhysX pushes ``actor`` out of what it overlaps at ≤ ``speed`` (m/s) — its
    rigid bodies' ``max_depenetration_velocity``, unbounded (1e32) by default; restored on exit.

    Why: a grip squeezes an object into the finger pads, and the overlap is what holds it; when the
    fingers open, the overlap left on one side was resolved at full speed and kicked the object away
    (docs/platform.md, "Objects kicked away at release"). Capped from the start of a grip, grasps that
    held before slipped (docs/platform.md), so the cap is for the release only.
    """
    bodies = rigid_bodies(actor)
    before = [b.max_depenetration_velocity for b in bodies]
    for b in bodies:
        b.max_depenetration_velocity = float(speed)
    try:
        yield
    finally:
        for b, v in zip(bodies, before):
            b.max_depenetration_velocity = v
