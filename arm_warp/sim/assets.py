"""Where the USD assets are, and how they are loaded into a ``newton.ModelBuilder`` and replicated to N worlds.

The stages under ``assets/usd`` are written by ``scripts/build_assets.py`` and committed; nothing here converts
anything. A missing or unreadable stage raises :class:`AssetError` with one sentence naming the file and the script.
"""

from __future__ import annotations

import os

import newton
import warp as wp
from pxr import Sdf, Usd

from .robot_spec import CONTACT_GAP, GRIPPER_JOINTS, GRIPPER_SPEED, ROBOTIQ_GRIP_FORCE_RANGE, SITES
from .robot_spec import UR5E_ARM_JOINTS as ARM_JOINTS

__all__ = [
    "ARM_JOINTS",
    "ASSET_DIR",
    "CONTACT_GAP",
    "GRIPPER_JOINTS",
    "GRIPPER_SPEED",
    "ROBOT_STAGE",
    "SITES",
    "AssetError",
    "add_robot",
    "asset_path",
    "build_robot_worlds",
    "open_stage",
]

ASSET_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "assets", "usd")
"""Folder of the committed USD stages."""
ROBOT_STAGE = "ur5e_2f85.usda"
"""The UR5e + Robotiq 2F-85 stage, relative to :data:`ASSET_DIR`."""


class AssetError(RuntimeError):
    """A committed asset is missing or unreadable."""


def asset_path(name: str) -> str:
    """Absolute path of an asset in :data:`ASSET_DIR`."""
    return os.path.join(ASSET_DIR, name)


def open_stage(path: str) -> Usd.Stage:
    """Open a USD stage, turning a missing, corrupt or empty file into one clear :class:`AssetError`."""
    hint = "regenerate it with `python scripts/build_assets.py` or restore it with `git checkout assets/usd`"
    if not os.path.isfile(path):
        raise AssetError(f"asset {path} is missing; {hint}")
    try:
        stage = Usd.Stage.Open(path, load=Usd.Stage.LoadAll)
    except Exception as exc:  # pxr raises Tf.ErrorException, whose text spans many lines
        first = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        raise AssetError(f"asset {path} cannot be read ({first.strip()}); {hint}") from None
    if stage is None or not stage.GetDefaultPrim():
        raise AssetError(f"asset {path} has no default prim; {hint}")
    for layer in stage.GetLayerStack(includeSessionLayers=False):
        for sub in layer.subLayerPaths:
            if Sdf.Layer.FindOrOpenRelativeToLayer(layer, sub) is None:
                raise AssetError(f"asset {path} refers to {sub}, which is missing or unreadable; {hint}")
    return stage


def add_robot(
    builder: newton.ModelBuilder,
    *,
    xform: wp.transform | None = None,
    grip_force: float | None = None,
    load_visual_shapes: bool = True,
) -> dict:
    """Add one UR5e + 2F-85 to ``builder`` from the committed stage.

    Args:
        builder: The builder of the (template) world.
        xform: Pose of the robot's base in the world; identity if omitted.
        grip_force: Force each jaw presses with once stalled [N]; the stage's value (235 N) if omitted. The 2F-85
            is adjustable between 20 and 235 N.
        load_visual_shapes: Whether the render meshes are loaded as non-colliding shapes.

    Returns:
        Newton's import result (``path_body_map``, ``path_joint_map``, … keyed by USD prim path).
    """
    stage = open_stage(asset_path(ROBOT_STAGE))
    low, high = ROBOTIQ_GRIP_FORCE_RANGE
    if grip_force is not None and not low <= grip_force <= high:
        raise ValueError(f"grip_force must lie in the 2F-85's range of {low:g} to {high:g} N, got {grip_force}")
    joint_start = builder.joint_count
    result = builder.add_usd(
        stage,
        xform=xform,
        enable_self_collisions=False,
        load_visual_shapes=load_visual_shapes,
        hide_collision_shapes=load_visual_shapes,
    )
    if grip_force is not None:
        for name in GRIPPER_JOINTS:
            joint = builder.joint_label.index(f"/ur5e/joints/{name}", joint_start)
            builder.joint_effort_limit[builder.joint_qd_start[joint]] = grip_force
    return result


def build_robot_worlds(
    world_count: int,
    *,
    device: str | None = None,
    spacing: float = 2.0,
    ground: bool = True,
    grip_force: float | None = None,
    load_visual_shapes: bool = False,
) -> newton.Model:
    """One robot per world, replicated ``world_count`` times and finalised on ``device``.

    Args:
        world_count: Number of worlds, at least 1.
        device: Warp device (``"cpu"``, ``"cuda:0"``); Warp's default if omitted.
        spacing: Distance between neighbouring worlds' origins [m] (visual only: worlds never interact).
        ground: Whether to add a ground plane shared by all worlds.
        grip_force: See :func:`add_robot`.
        load_visual_shapes: See :func:`add_robot`; off by default because simulation needs only the colliders.
    """
    if world_count < 1:
        raise ValueError(f"world_count must be at least 1, got {world_count}")
    template = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(template)
    add_robot(template, grip_force=grip_force, load_visual_shapes=load_visual_shapes)
    builder = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
    builder.replicate(template, world_count, spacing=(spacing, spacing, 0.0))
    if ground:
        builder.add_ground_plane(cfg=newton.ModelBuilder.ShapeConfig(gap=CONTACT_GAP))
    return builder.finalize(device=device)
