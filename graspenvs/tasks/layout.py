"""Laying out a scene's objects deterministically from the reset seed: a settled pile, or objects apart.

:class:`PileLayout` is a mixin of :class:`~graspenvs.tasks.clutter_base.ClutterTableEnv`: it uses the
env's ``objects``, ``specs``, ``_rng`` (seeded by the reset), ``scene`` and the object helpers
(``on_table``, ``remove_object``, ``_set_kinematic``, ``_is_parked``). Same seed → the same settled
poses bit for bit (CPU physics is deterministic for the same sequence of calls).
"""

from __future__ import annotations

import numpy as np
import sapien
import torch

from graspenvs.relations import OFF_TABLE_Z

__all__ = ["PileLayout", "bounding_radius"]


def bounding_radius(spec) -> float:
    """Radius (m) of the sphere around the object's bounding box (mesh origin = box centre)."""
    return 0.5 * float(np.linalg.norm(spec.size))


class PileLayout:
    """Dropping a pile, scattering objects apart, settling, and removing objects that rolled away."""

    pile_radius = 0.10          # m, drop disc around pile_center
    drop_batch = 3              # objects released together; then the pile settles
    drop_clearance = 0.01       # m gap between an object's lowest point and the pile top at release
    settle_lin_vel = 5e-3       # m/s: a pile is static when every object is below both limits
    settle_ang_vel = 5e-2       # rad/s
    settle_max_steps = 300      # physics steps (3 s at 100 Hz) before giving up on "static"
    on_table_max_dist = 0.25    # m from the pile centre; objects that ended farther are re-dropped
    redrop_rounds = 2           # re-drops of objects that rolled away, before they are removed

    def _drop_pile(self, indices: list[int], center=None) -> None:
        """Release the objects ``indices`` a few at a time just above a pile at ``center`` (default
        ``pile_center``), settling after each batch.

        Objects that rolled out of the pile region are dropped again (up to ``redrop_rounds`` times);
        any still outside afterwards are removed, so ``objects_initial`` may be below ``num_objects``.
        """
        center = np.asarray(self.pile_center if center is None else center, dtype=np.float64)
        order = [int(indices[i]) for i in self._rng.permutation(len(indices))]
        for _ in range(1 + self.redrop_rounds):
            for start in range(0, len(order), self.drop_batch):
                self._drop_batch(order[start: start + self.drop_batch], center)
            order = [i for i in self._outside_pile() if i in indices]
            if not order:
                return

    def _scatter(self, indices: list[int], center, radius: float, gap: float = 0.02) -> None:
        """Lay the objects ``indices`` out apart from each other in a disc (A²'s place scenes).

        Each object gets a random xy whose bounding circle keeps ``gap`` metres from the others
        (rejection sampling) and a random yaw, and is released from just above the table in its
        upright (catalogue) orientation; then all settle. When 50 tries find no free spot, it goes on
        the best one found, released above the objects it would overlap (overlapping bodies would be
        pushed apart violently by the solver and fly off).
        """
        center = np.asarray(center, dtype=np.float64)
        placed: list[tuple[np.ndarray, float, float]] = []  # (xy, radius, top z)
        for i in [int(indices[k]) for k in self._rng.permutation(len(indices))]:
            spec = self.specs[i]
            r = 0.5 * float(np.hypot(spec.size[0], spec.size[1]))
            best, best_clear = None, -np.inf
            for _ in range(50):
                xy = center + radius * np.sqrt(self._rng.uniform()) * self._unit(self._rng.uniform(0, 2 * np.pi))
                clear = min((np.linalg.norm(xy - p) - r - rp for p, rp, _ in placed), default=np.inf)
                if clear > best_clear:
                    best, best_clear = xy, clear
                if clear >= gap:
                    break
            base = max((top for p, rp, top in placed if np.linalg.norm(best - p) < r + rp), default=0.0)
            z = base + 0.5 * spec.size[2] + self.drop_clearance
            placed.append((best, r, z + 0.5 * spec.size[2]))
            yaw = self._rng.uniform(-np.pi, np.pi)
            self._set_kinematic(i, False)
            self.objects[i].set_pose(sapien.Pose(p=[best[0], best[1], z],
                                                 q=[np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]))
            self.objects[i].set_linear_velocity(torch.zeros(1, 3))
            self.objects[i].set_angular_velocity(torch.zeros(1, 3))
        self.settle()

    @staticmethod
    def _unit(angle: float) -> np.ndarray:
        return np.array([np.cos(angle), np.sin(angle)])

    def _drop_batch(self, batch: list[int], center: np.ndarray) -> None:
        from scipy.spatial.transform import Rotation

        top = self._pile_top()
        placed: list[tuple[np.ndarray, float, float]] = []  # (xy, radius, z) of this batch
        for i in batch:
            radius = bounding_radius(self.specs[i])
            xy = center + self.pile_radius * np.sqrt(self._rng.uniform()) * self._unit(
                self._rng.uniform(0, 2 * np.pi))
            z = top + radius + self.drop_clearance
            for xy_o, r_o, z_o in placed:  # stack above batch-mates it would overlap
                if np.linalg.norm(xy - xy_o) < radius + r_o:
                    z = max(z, z_o + r_o + radius + self.drop_clearance)
            placed.append((xy, radius, z))
            q_xyzw = Rotation.random(random_state=self._rng).as_quat()
            self._set_kinematic(i, False)
            self.objects[i].set_pose(sapien.Pose(p=[xy[0], xy[1], z], q=[q_xyzw[3], *q_xyzw[:3]]))
            self.objects[i].set_linear_velocity(torch.zeros(1, 3))
            self.objects[i].set_angular_velocity(torch.zeros(1, 3))
        self.settle()

    def _outside_pile(self) -> list[int]:
        """Objects on the table that ended off the table or outside the region around ``view_center``."""
        c = np.asarray(self.view_center)
        out = []
        for i in self.on_table():
            p = self.objects[i].pose.p[0].numpy()
            if p[2] < OFF_TABLE_Z or np.linalg.norm(p[:2] - c) > self.on_table_max_dist:
                out.append(i)
        return out

    def _pile_top(self) -> float:
        """Highest point (m) of the objects already on the table, 0 for an empty table."""
        tops = [0.0]
        for i in self.on_table():
            if not self._is_parked(i):
                tops.append(float(self.objects[i].pose.p[0, 2]) + bounding_radius(self.specs[i]))
        return max(tops)

    def _remove_fallen(self) -> None:
        for i in self._outside_pile():
            self.remove_object(i)

    def settle(self, max_steps: int | None = None) -> int:
        """Step physics (robot holding its pose) until every object on the table is static.

        Returns the number of physics steps taken.
        """
        max_steps = self.settle_max_steps if max_steps is None else max_steps
        live = [o for i, o in enumerate(self.objects) if i not in self.removed and not self._is_parked(i)]
        for step in range(1, max_steps + 1):
            self.scene.step()
            if step % 10 == 0 and all(
                float(torch.linalg.norm(o.linear_velocity[0])) < self.settle_lin_vel
                and float(torch.linalg.norm(o.angular_velocity[0])) < self.settle_ang_vel for o in live):
                return step
        return max_steps
