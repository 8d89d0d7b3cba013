"""The target variants' geometry as the scripted controller and the reports read it from their committed stage.

The rest each variant is authored in (``rest_records``: its centre of mass's height and tipping angle, which
``arm_warp.authoring.props_usd`` records in the body prim's ``customData``), and how wide it is across the gripper's
fingers for every horizontal closing direction. A top-down grasp closes the pads along a horizontal direction
u = (cos φ, sin φ, 0); what they must span is the object's extent along u, max(p·u) − min(p·u) over the points p of
its colliders (a box's corners, a cylinder's rims, a hull's vertices). The scripted controller closes along the
narrowest extent, at the middle of it. A variant no top-down grasp holds is one whose narrowest extent at rest is
wider than ``HOLD_WIDTH`` (the task's "held" test needs both fingers stalled more than ``FINGER_MARGIN`` from their
open limit) or that is lower than ``MIN_CONTACT_HEIGHT``.

Host-side numpy over the committed stage: nothing here runs in a step.
"""

from __future__ import annotations

import numpy as np
from pxr import Usd, UsdGeom, UsdPhysics

from . import assets
from .robot_spec import ROBOTIQ_STROKE
from .tasks.base import FINGER_MARGIN

CLOSING_ANGLES = np.radians(np.arange(0.0, 180.0, 0.5))
"""Closing directions φ in the xy plane at which widths are measured [rad], shape ``(360,)``; φ and φ + π close
along the same line."""
HOLD_WIDTH = ROBOTIQ_STROKE - 2.0 * float(FINGER_MARGIN)
"""Widest object the "held" test can count as held [m]: each finger more than ``FINGER_MARGIN`` past open."""
WIDTH_TOLERANCE = 0.001
"""Closing directions whose widths are within this of the narrowest count as equally narrow [m]."""
MIN_CONTACT_HEIGHT = 0.01
"""Lowest object the pads can press on with their lower edges clear of the bench [m]."""
RIM_POINTS = 128
"""Points on each rim of a cylinder."""


def closing_widths(points: np.ndarray, angles: np.ndarray = CLOSING_ANGLES) -> tuple[np.ndarray, np.ndarray]:
    """The extent of ``points`` along each closing direction, and the middle of it.

    Args:
        points: Points [m] in a frame whose z is up, shape ``(..., P, 3)``.
        angles: Closing directions φ [rad], shape ``(A,)``.

    Returns:
        The widths [m] and the middles' coordinates along each direction [m], each of shape ``(..., A)``.
    """
    along = points[..., :2] @ np.stack([np.cos(angles), np.sin(angles)])
    high, low = along.max(axis=-2), along.min(axis=-2)
    return high - low, 0.5 * (high + low)


def _points_of(prim: Usd.Prim) -> np.ndarray:
    """A collider's points in its own frame [m], shape ``(P, 3)``."""
    if prim.IsA(UsdGeom.Mesh):
        return np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(), dtype=float)
    if prim.IsA(UsdGeom.Cube):
        half = 0.5 * UsdGeom.Cube(prim).GetSizeAttr().Get()
        return half * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    if prim.IsA(UsdGeom.Cylinder):
        cylinder = UsdGeom.Cylinder(prim)
        r, h = cylinder.GetRadiusAttr().Get(), cylinder.GetHeightAttr().Get()
        assert cylinder.GetAxisAttr().Get() == UsdGeom.Tokens.z, prim.GetPath()
        a = np.linspace(0.0, 2.0 * np.pi, RIM_POINTS, endpoint=False)
        rim = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
        return np.concatenate([np.column_stack([rim, np.full(RIM_POINTS, z)]) for z in (-h / 2, h / 2)])
    raise assets.AssetError(f"{prim.GetPath()}: a target's colliders must be cubes, cylinders or meshes")


def variant_names(stage_name: str, root: str) -> list[str]:
    """The rigid bodies under ``root`` of a committed stage, in the stage's order (the scene's variant ids)."""
    stage = assets.open_stage(assets.asset_path(stage_name))
    return [p.GetName() for p in stage.GetPrimAtPath(root).GetChildren() if p.HasAPI(UsdPhysics.RigidBodyAPI)]


def variant_points(stage_name: str, root: str, names: list[str]) -> np.ndarray:
    """The collider points of each variant ``names`` under ``root`` of a committed stage, in its body frame.

    Returns:
        Points [m], shape ``(len(names), P, 3)``; a variant with fewer than P points repeats its first.
    """
    path = assets.asset_path(stage_name)
    stage = assets.open_stage(path)
    cache = UsdGeom.XformCache()
    out = []
    for name in names:
        body = stage.GetPrimAtPath(f"{root}/{name}")
        if not body:
            raise assets.AssetError(f"{path} has no {root}/{name}; rebuild it with scripts/build_assets.py")
        points = []
        for prim in Usd.PrimRange(body.GetChild("collisions")):
            if prim.IsA(UsdGeom.Gprim):
                to_body = np.array(cache.ComputeRelativeTransform(prim, body)[0])  # row vectors: p' = p M
                local = _points_of(prim)
                points.append(local @ to_body[:3, :3] + to_body[3, :3])
        out.append(np.concatenate(points))
    count = max(len(p) for p in out)
    return np.stack([np.concatenate([p, np.repeat(p[:1], count - len(p), axis=0)]) for p in out])


def rest_records(stage_name: str, root: str, names: list[str]) -> list[dict[str, float]]:
    """The rest of each variant ``names`` under ``root``: ``comHeight``, its centre of mass's height over the bench
    [m], and ``tippingAngle``, the tilt that carries it over the nearest edge of what it stands on [rad]."""
    stage = assets.open_stage(assets.asset_path(stage_name))
    out = []
    for name in names:
        rest = stage.GetPrimAtPath(f"{root}/{name}").GetCustomDataByKey("arm_warp:rest")
        if not rest:
            path = assets.asset_path(stage_name)
            raise assets.AssetError(f"{path}: {root}/{name} records no rest; rebuild it with scripts/build_assets.py")
        out.append({key: float(value) for key, value in rest.items()})
    return out


def narrow_sides(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each object's narrowest horizontal direction in its body frame at rest, and how the fingers' alignment with it
    repeats (the fold k of the reward's alignment term, ``RewardConfig.w_align``).

    Args:
        points: Collider points [m] of each object in its body frame, shape ``(V, P, 3)``.

    Returns:
        The directions [rad] in [0, π) and the folds, each of shape ``(V,)``: 0 where the object fits within
        ``HOLD_WIDTH`` across every direction (any yaw holds it), 4 where the direction 90° away is as narrow (within
        ``WIDTH_TOLERANCE``; a box's footprint), 2 otherwise (one narrow direction, as a lying cylinder's axis).
    """
    width, _ = closing_widths(points)
    rows = np.arange(len(width))
    k = np.argmin(width, axis=1)
    quarter = (k + len(CLOSING_ANGLES) // 2) % len(CLOSING_ANGLES)  # the angles span π: half of them is π/2
    square = width[rows, quarter] <= width[rows, k] + WIDTH_TOLERANCE
    fold = np.where(width.max(axis=1) <= HOLD_WIDTH, 0, np.where(square, 4, 2))
    return CLOSING_ANGLES[k], fold


def holdable(points: np.ndarray) -> np.ndarray:
    """Whether some top-down grasp can hold each object at rest in its body frame (the frame on the bench).

    Args:
        points: Collider points [m] of each object in its body frame, shape ``(V, P, 3)``.

    Returns:
        Shape ``(V,)``: the narrowest width is within ``HOLD_WIDTH``, and the object is at least
        ``MIN_CONTACT_HEIGHT`` tall.
    """
    width, _ = closing_widths(points)
    return (width.min(axis=-1) <= HOLD_WIDTH) & (points[..., 2].max(axis=-1) >= MIN_CONTACT_HEIGHT)
