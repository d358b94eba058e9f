"""Contact queries on the PhysX scene: what touches an object, the palm, both fingers.

:class:`ContactQueries` is a mixin of :class:`~graspenvs.tasks.clutter_base.ClutterTableEnv`; call
:meth:`~ContactQueries._index_contact_entities` after every scene rebuild (the env does it in
``_after_reconfigure``). Forces are contact impulses over the physics time step, in newtons.
"""

from __future__ import annotations

import numpy as np

from graspenvs.sapien_handles import entity

__all__ = ["ContactQueries", "contact_force"]


def contact_force(contact, timestep: float) -> float:
    """Magnitude (N) of a PhysX contact: the summed point impulses over the physics time step."""
    return sum(np.linalg.norm(pt.impulse) for pt in contact.points) / timestep


class ContactQueries:
    """Contact forces between the scene objects, the table, the ground and the robot."""

    def _index_contact_entities(self) -> None:
        """Map the PhysX entities of the fingers, the hand, the robot, the table and the objects."""
        agent = self.agent
        self._finger_entities = (entity(agent.finger1_link), entity(agent.finger2_link))
        self._hand_entity = entity(next(link for link in agent.robot.get_links() if link.name == "panda_hand"))
        self._robot_entities = {entity(link) for link in agent.robot.get_links()}
        self._object_entities = {entity(o): i for i, o in enumerate(self.objects)}
        self._table_entity, self._ground_entity = entity(self.table_scene.table), entity(self.table_scene.ground)

    def _contacts(self, involving=None):
        """(entity a, entity b, force N) of the current contacts; with ``involving`` (a set of entities),
        only the contacts that touch one of them (the impulses of the others are never summed)."""
        dt = self.scene.timestep
        for c in self.scene.px.get_contacts():
            a, b = c.bodies[0].entity, c.bodies[1].entity
            if involving is not None and a not in involving and b not in involving:
                continue
            yield a, b, contact_force(c, dt)

    def contacts_of(self, i: int, min_force: float = 0.05) -> dict[str, float]:
        """Contact forces (N) on scene object ``i``, summed per partner.

        Partners: ``"table"``, ``"ground"``, ``"finger"`` (either Panda finger), ``"robot"`` (any other
        robot link) and ``"obj<j>"`` for scene object ``j``. Resting contacts count (their impulse
        carries the weight), so this is meaningful on a settled scene.
        """
        me = entity(self.objects[i])
        table, ground, robot = self._table_entity, self._ground_entity, self._robot_entities
        out: dict[str, float] = {}
        for a, b, f in self._contacts({me}):
            other = b if a is me else a if b is me else None
            if other is None or f < min_force:
                continue
            if other is table:
                key = "table"
            elif other is ground:
                key = "ground"
            elif other in self._finger_entities:
                key = "finger"
            elif other in robot:
                key = "robot"
            elif other in self._object_entities:
                key = f"obj{self._object_entities[other]}"
            else:
                continue
            out[key] = out.get(key, 0.0) + f
        return out

    def palm_contact_force(self) -> float:
        """Largest contact force (N) on the hand body (not the fingers) against a scene object."""
        worst = 0.0
        for a, b, f in self._contacts({self._hand_entity}):
            if a in self._object_entities or b in self._object_entities:
                worst = max(worst, f)
        return worst

    def objects_between_fingers(self, min_force: float = 0.5) -> list[int]:
        """Scene object indices touched by both fingers with at least ``min_force`` N each."""
        touched: list[dict[int, float]] = [{}, {}]
        for a, b, f in self._contacts(set(self._finger_entities)):
            for k, finger in enumerate(self._finger_entities):
                other = b if a is finger else a if b is finger else None
                if other is not None and other in self._object_entities and f >= min_force:
                    idx = self._object_entities[other]
                    touched[k][idx] = touched[k].get(idx, 0.0) + f
        return sorted(set(touched[0]) & set(touched[1]))
