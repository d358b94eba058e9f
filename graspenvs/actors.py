"""Build ManiSkill actors from catalogue entries (:class:`graspenvs.objects.ObjectSpec`)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import sapien
import trimesh
from mani_skill.utils.structs import Actor

from graspenvs.objects import ObjectSpec, mesh_paths
from graspenvs.sapien_handles import rigid_bodies

# PhysX has no rolling friction: damping keeps low-poly round objects from rolling forever
# (docs/platform.md). Linear damping stays small so falls and lifts are not visibly slowed.
ANGULAR_DAMPING = 1.0
LINEAR_DAMPING = 0.05
RESTITUTION = 0.0


@lru_cache(maxsize=4096)
def mesh_volume(path: str) -> float:
    """Volume (m³) of a mesh file, read once per process (mesh folders are named by a content hash)."""
    return float(trimesh.load(path, force="mesh").volume)


def build_object(scene, spec: ObjectSpec, name: str, initial_pose: sapien.Pose) -> Actor:
    """A dynamic actor with one convex collision shape per part and the coloured visual mesh.

    The density is chosen so the actor's mass equals ``spec.mass`` (kg).
    """
    visual, parts = mesh_paths(spec)
    scale = [float(spec.geometry.get("scale", 1.0))] * 3
    volumes = [mesh_volume(str(p)) * scale[0] ** 3 for p in parts]
    density = spec.mass / max(sum(volumes), 1e-9)
    material = sapien.pysapien.physx.PhysxMaterial(
        static_friction=spec.friction, dynamic_friction=spec.friction, restitution=RESTITUTION)
    builder = scene.create_actor_builder()
    if spec.geometry.get("kind") == "ycb":
        # ManiSkill's YCB collision file holds several convex pieces, one per mesh group.
        builder.add_multiple_convex_collisions_from_file(str(parts[0]), scale=scale, material=material,
                                                         density=density)
        builder.add_visual_from_file(str(visual), scale=scale)  # textured: keep its own material
    else:
        for p in parts:
            builder.add_convex_collision_from_file(str(p), material=material, density=density)
        builder.add_visual_from_file(str(visual), material=sapien.render.RenderMaterial(
            base_color=list(np.asarray(spec.rgba, dtype=float))))
    builder.initial_pose = initial_pose
    actor = builder.build(name=name)
    for body in rigid_bodies(actor):
        body.angular_damping = ANGULAR_DAMPING
        body.linear_damping = LINEAR_DAMPING
    return actor
