"""A single ray against a single shape, primitive or mesh: the one use of a private Newton API in arm_warp.

The realised occlusion (``occluders``) asks, per ray, how far the target is and how far each occluder is, shape by
shape. Newton's public ray casting (``newton.sensors.SensorCamera``) answers only the nearest hit over the whole scene,
so it cannot tell an occluder in front of the target from one in front of nothing. Newton 1.8 does not re-export its
ray–shape intersections; this module imports them from ``newton._src.geometry.raycast`` and is the only place that
does, so a Newton upgrade that moves them touches one import.
"""

from __future__ import annotations

import newton
import warp as wp
from newton._src.geometry.raycast import map_ray_to_local, ray_intersect_mesh, ray_intersect_shape

from ..sensors.frames import site_transform

MESH_MAX_DISTANCE = 10.0
"""Farthest mesh hit reported [m]."""


@wp.struct
class RayScene:
    """The model's shapes as a ray sees them, and the bodies' poses of the state to cast in."""

    body_q: wp.array[wp.transform]
    shape_body: wp.array[int]
    shape_transform: wp.array[wp.transform]
    shape_type: wp.array[int]
    shape_scale: wp.array[wp.vec3]
    shape_source_ptr: wp.array[wp.uint64]


def ray_scene(model, state) -> RayScene:
    """The ``RayScene`` of ``model``'s shapes in ``state``."""
    scene = RayScene()
    scene.body_q = state.body_q
    for name in ("shape_body", "shape_transform", "shape_type", "shape_scale", "shape_source_ptr"):
        setattr(scene, name, getattr(model, name))
    return scene


@wp.func
def ray_hit(scene: RayScene, shape: int, origin: wp.vec3, direction: wp.vec3) -> float:
    """Distance along a unit ray to a shape (primitive or mesh), or -1 for a miss (or for ``shape`` -1)."""
    if shape < 0:
        return -1.0
    pose = site_transform(scene.body_q, scene.shape_body, scene.shape_transform, shape)
    kind = scene.shape_type[shape]
    scale = scene.shape_scale[shape]
    if kind == newton.GeoType.MESH or kind == newton.GeoType.CONVEX_MESH:
        local_o, local_d = map_ray_to_local(pose, origin, direction)
        mesh = scene.shape_source_ptr[shape]
        t, _n, _u, _v, _f = ray_intersect_mesh(local_o, local_d, scale, mesh, False, wp.static(MESH_MAX_DISTANCE))
        return t
    t, _n = ray_intersect_shape(pose, scale, kind, origin, direction, False)
    return t
