"""One template world per task, replicated to N worlds, with the per-world index maps the kernels need.

A world holds: the workbench (static), the UR5e + 2F-85 (fixed base at the world origin), one *target* body whose
geometry is a Newton body variant (the 25-object library for grasp and place, the two pegs for assembly, selected
per world on every reset), the task's kinematic prop (the container for place, the slotted base for assembly) and
a kinematic occluder panel, which the camera sees and nothing collides with. A floor catches
what falls off the bench.

All worlds share one origin (separate worlds never interact), so a pose means the same in every world; the USD
export spreads them out for viewing. Body variants need Newton's collision pipeline (``use_mujoco_contacts=False``).
"""

from __future__ import annotations

import dataclasses

import newton
import numpy as np
import warp as wp
from newton import BodyFlags
from pxr import Usd

from . import assets
from .prop_spec import MATERIALS

FLOOR_HEIGHT = -0.75
"""Height of the floor below the bench top [m]."""
BACKGROUND_SHAPES = ("/workbench/top", "ground_plane")
"""Shapes that carry the world's background texture in the camera image."""
SYMMETRY_NONE, SYMMETRY_AXIAL, SYMMETRY_SQUARE, SYMMETRY_CUBE = range(4)
"""Rotational symmetry of a target's shape about its body frame: none (the polyhedra), about its z axis and its
flip (cylinders, the round peg), the square prism's eight rotations (the square peg), the cube's 24; the orientation
error counts the smallest angle to a rotation of the true pose under these."""
PARKED = (0.0, 2.0, -0.7)
"""Where unused kinematic props wait, out of reach and out of view [m]."""


@dataclasses.dataclass
class Scene:
    """A finalised Newton model of N worlds and where each thing sits in it.

    Index arrays hold model-wide indices, shape ``(world_count,)`` unless stated; all are on the model's device.
    """

    task: str
    """The name of the task the worlds were built for."""
    model: newton.Model
    world_count: int
    variant_names: list[str]
    """Names of the target's variants (objects or pegs), in variant-id order."""
    variant_kind: np.ndarray
    """Per variant: 0 cube or square peg, 1 cylinder or round peg, 2 polyhedron (host array)."""
    variant_material: np.ndarray
    """Per variant: the material it is authored in, an index into ``prop_spec.MATERIALS`` (host array); its density
    is the one the episode's material scales the mass from."""
    variant_symmetry: wp.array
    """Per variant: its ``SYMMETRY_*`` class, ``(variant_count,)`` int32."""
    variant_center: wp.array
    """Per variant: the centre of its bounding sphere in the target body's frame [m], ``(variant_count,)`` vec3."""
    variant_radius: wp.array
    """Per variant: the radius of its bounding sphere about ``variant_center`` [m], ``(variant_count,)``."""
    bodies_per_world: int
    arm_q_start: wp.array
    """Start of the arm's six joint coordinates in ``joint_q``, per world."""
    arm_qd_start: wp.array
    """Start of the arm's six joint speeds in ``joint_qd`` (and ``joint_f``), per world."""
    finger_q: wp.array
    """``joint_q`` index (also of ``Control.joint_target_q``, which has ``joint_q``'s layout) of the left and right
    finger, shape ``(world_count, 2)``; beyond world 0 it differs from ``finger_qd`` (each world's free joints have
    seven coordinates and six speeds)."""
    finger_qd: wp.array
    """``joint_qd`` index of the left and right finger, shape ``(world_count, 2)``."""
    target_body: wp.array
    target_q_start: wp.array
    """Start of the target's free joint (7 coordinates) in ``joint_q``."""
    target_qd_start: wp.array
    prop_body: wp.array
    """The container or slotted base; -1 for grasp."""
    prop_q_start: wp.array
    prop_qd_start: wp.array
    occluder_body: wp.array
    """The occluder panel."""
    occluder_q_start: wp.array
    occluder_qd_start: wp.array
    gripper_body: wp.array
    """The gripper base (``robotiq_base``), whose parent-joint wrench the F/T sensor reads."""
    site_shape: dict[str, wp.array]
    """Shape index per world of each robot site (``tcp``, ``wrist_camera``, …) and prop site."""
    target_shapes: wp.array
    """Collider shape rows of the target body, shape ``(world_count, rows)``; empty rows are -1."""
    pad_shapes: wp.array
    """Left and right pad collider per world, shape ``(world_count, 2)``."""
    arm_torque_limit: wp.array
    """Torque limits of the six arm joints [N·m], shape ``(6,)``."""
    world_articulations: np.ndarray
    """Articulation indices per world (host array, shape ``(world_count, articulations)``)."""


def _load(name: str, root: str | None = None) -> newton.ModelBuilder:
    builder = _builder()
    builder.add_usd(assets.open_stage(assets.asset_path(name)), root_path=root or "/", load_visual_shapes=True)
    return builder


def _builder() -> newton.ModelBuilder:
    builder = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
    builder.rigid_gap = assets.CONTACT_GAP
    return builder


def _variants(stage_name: str, root: str) -> tuple[list[str], list[int]]:
    """The bodies under ``root`` of a stage, and the material each one's colliders are bound to."""
    stage = assets.open_stage(assets.asset_path(stage_name))
    prim = stage.GetPrimAtPath(root)
    names, materials = [], []
    for child in prim.GetChildren():
        if child.GetName() == "materials" or not child.IsA(Usd.Typed):
            continue
        names.append(child.GetName())
        bound = {
            target.name
            for p in Usd.PrimRange(child)
            if p.HasRelationship("material:binding:physics")
            for target in p.GetRelationship("material:binding:physics").GetTargets()
        }
        if len(bound) != 1 or not bound <= set(MATERIALS):
            raise assets.AssetError(
                f"{assets.asset_path(stage_name)}: {child.GetPath()} must bind its colliders to one of the materials "
                f"{', '.join(MATERIALS)}, not {sorted(bound) or 'none'}; rebuild them with scripts/build_assets.py"
            )
        materials.append(list(MATERIALS).index(bound.pop()))
    return names, materials


def _bounding_sphere(builder: newton.ModelBuilder) -> tuple[np.ndarray, float]:
    """Centre (body frame) and radius [m] of a sphere around a single-body builder's colliders (boxes, cylinders,
    meshes): the centre of their bounding box and the farthest point from it."""
    points = []
    for s in range(builder.shape_count):
        if builder.shape_flags[s] & int(newton.ShapeFlags.SITE):
            continue
        pose = np.array(builder.shape_transform[s], dtype=np.float64)
        scale = np.array(builder.shape_scale[s], dtype=np.float64)
        kind = builder.shape_type[s]
        if kind == newton.GeoType.BOX:
            corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * scale
        elif kind == newton.GeoType.CYLINDER:
            angle = np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False)
            ring = np.stack([scale[0] * np.cos(angle), scale[0] * np.sin(angle)], axis=1)
            corners = np.concatenate([np.c_[ring, np.full(64, z)] for z in (-scale[1], scale[1])])
        elif kind in (newton.GeoType.MESH, newton.GeoType.CONVEX_MESH):
            corners = np.asarray(builder.shape_source[s].vertices, dtype=np.float64) * scale
        else:
            raise assets.AssetError(f"a target variant has a collider of type {kind}, which the occlusion cannot bound")
        rotation = wp.quat(*pose[3:])
        points.append(np.array([wp.quat_rotate(rotation, wp.vec3(*c)) for c in corners]) + pose[:3])
    points = np.concatenate(points)
    center = 0.5 * (points.min(axis=0) + points.max(axis=0))
    return center, float(np.linalg.norm(points - center, axis=1).max())


def _variant_symmetry(name: str) -> int:
    if name.startswith("cube"):
        return SYMMETRY_CUBE
    if name.startswith("peg_square"):
        return SYMMETRY_SQUARE
    if name.startswith(("cylinder", "peg_round")):
        return SYMMETRY_AXIAL
    return SYMMETRY_NONE


def _variant_kind(name: str) -> int:
    if name.startswith(("cube", "peg_square")):
        return 0
    if name.startswith(("cylinder", "peg_round")):
        return 1
    return 2


def _add_kinematic(template: newton.ModelBuilder, stage: str) -> int:
    """Add a single-body prop stage as a kinematic free body; returns its body index."""
    template.add_usd(assets.open_stage(assets.asset_path(stage)), load_visual_shapes=True)
    body = template.body_count - 1
    template.body_flags[body] = int(BodyFlags.KINEMATIC)
    return body


def build_template(task, *, load_visual_shapes: bool = False) -> tuple[newton.ModelBuilder, dict]:
    """The template world of ``task`` (a ``tasks.Task`` class: its target and prop stages) and the local indices of
    its parts."""
    template = _builder()
    template.add_usd(assets.open_stage(assets.asset_path("workbench.usda")), load_visual_shapes=True)
    bench_shapes = list(range(template.shape_count))
    robot_shape_start = template.shape_count
    assets.add_robot(template, load_visual_shapes=load_visual_shapes)
    # The base is bolted onto the bench: its colliders overlap the top by design.
    base = template.body_label.index("/ur5e/base_link")
    for shape in range(robot_shape_start, template.shape_count):
        if template.shape_body[shape] == base:
            for bench in bench_shapes:
                template.add_shape_collision_filter_pair(bench, shape)

    stage, root = task.target_stage
    names, materials = _variants(stage, root)
    variants = [_load(stage, f"{root}/{name}") for name in names]
    target = template.add_body(xform=wp.transform(wp.vec3(*PARKED), wp.quat_identity()), label="target")
    template.add_body_variants(target, variants)
    bounds = [_bounding_sphere(v) for v in variants]
    local = {
        "target": target,
        "variant_names": names,
        "variant_material": materials,
        "variant_center": np.array([c for c, _ in bounds], dtype=np.float32),
        "variant_radius": np.array([r for _, r in bounds], dtype=np.float32),
        "prop": -1,
    }
    if task.prop_stage is not None:
        local["prop"] = _add_kinematic(template, task.prop_stage)
    local["occluder"] = _add_kinematic(template, "occluder.usda")
    return template, local


def _make_colliders_visible(builder: newton.ModelBuilder, target_bodies: np.ndarray) -> None:
    """What the ray-traced sensors see: every collider (the robot is loaded without its render meshes, and the
    bench top is a collider only) and the visual-only occluders, but no site. The target keeps its variant's own
    visual shape, which the variant rows manage."""
    visible, collide, site = (
        int(f) for f in (newton.ShapeFlags.VISIBLE, newton.ShapeFlags.COLLIDE_SHAPES, newton.ShapeFlags.SITE)
    )
    targets = {int(b) for b in target_bodies}
    for shape, flags in enumerate(builder.shape_flags):
        if builder.shape_body[shape] in targets:
            continue
        if flags & site:
            builder.shape_flags[shape] = flags & ~visible
        elif flags & collide:
            builder.shape_flags[shape] = flags | visible


def build_scene(task, world_count: int, *, device: str | None = None) -> Scene:
    """Build ``world_count`` worlds of ``task`` (a ``tasks.Task`` class) on ``device``."""
    if world_count < 1:
        raise ValueError(f"world_count must be at least 1, got {world_count}")
    template, local = build_template(task)
    per_world = template.body_count
    builder = _builder()
    builder.replicate(template, world_count)
    builder.add_ground_plane(height=FLOOR_HEIGHT, cfg=newton.ModelBuilder.ShapeConfig(gap=assets.CONTACT_GAP))
    _make_colliders_visible(builder, local["target"] + per_world * np.arange(world_count))
    model = builder.finalize(device=device)

    labels = list(model.joint_label)
    joint_world = model.joint_world.numpy()
    q_start = model.joint_q_start.numpy()
    qd_start = model.joint_qd_start.numpy()
    joint_child = model.joint_child.numpy()
    body_world = model.body_world.numpy()

    def per_world_joint(label: str) -> np.ndarray:
        idx = np.array([i for i, name in enumerate(labels) if name == label])
        assert len(idx) == world_count and (joint_world[idx] == np.arange(world_count)).all(), label
        return idx

    def joint_of_body(body_local: int) -> np.ndarray:
        bodies = body_local + per_world * np.arange(world_count)
        assert (body_world[bodies] == np.arange(world_count)).all()
        lookup = {int(c): j for j, c in enumerate(joint_child)}
        return np.array([lookup[int(b)] for b in bodies])

    def arr(x, dtype=wp.int32):
        return wp.array(np.ascontiguousarray(x, dtype=np.int32), dtype=dtype, device=model.device)

    arm0 = per_world_joint("/ur5e/joints/shoulder_pan_joint")
    finger_joints = [per_world_joint(f"/ur5e/joints/{n}") for n in assets.GRIPPER_JOINTS]
    target_joint = joint_of_body(local["target"])
    worlds = np.arange(world_count)
    prop_joint = joint_of_body(local["prop"]) if local["prop"] >= 0 else None
    occluder_joint = joint_of_body(local["occluder"])

    shape_labels = list(model.shape_label)
    shape_world = model.shape_world.numpy()
    shape_body = model.shape_body.numpy()

    def per_world_shape(label: str) -> np.ndarray:
        idx = np.array([i for i, name in enumerate(shape_labels) if name == label])
        assert len(idx) == world_count and (shape_world[idx] == worlds).all(), label
        return idx

    sites = {
        name: arr(per_world_shape(f"/ur5e/{'wrist_3_link' if name == 'tool0' else 'robotiq_base'}/{name}"))
        for name in assets.SITES
    }
    target_bodies = local["target"] + per_world * worlds
    flags = model.shape_flags.numpy()
    not_site = (flags & int(newton.ShapeFlags.SITE)) == 0
    target_rows = [np.flatnonzero((shape_body == b) & not_site) for b in target_bodies]
    rows = max(len(r) for r in target_rows)
    target_shapes = np.full((world_count, rows), -1, dtype=np.int32)
    for w, r in enumerate(target_rows):
        target_shapes[w, : len(r)] = r
    pads = np.stack(
        [per_world_shape(f"/ur5e/{s}_finger/collisions/{s}_inner_finger_pad_collision_0") for s in ("left", "right")],
        axis=1,
    )
    torque = model.joint_effort_limit.numpy()[qd_start[arm0[0]] : qd_start[arm0[0]] + 6]
    art_world = model.articulation_world.numpy()
    world_arts = np.stack([np.flatnonzero(art_world == w) for w in worlds])
    return Scene(
        task=task.name,
        model=model,
        world_count=world_count,
        variant_names=local["variant_names"],
        variant_kind=np.array([_variant_kind(n) for n in local["variant_names"]], dtype=np.int32),
        variant_material=np.array(local["variant_material"], dtype=np.int32),
        variant_symmetry=arr([_variant_symmetry(n) for n in local["variant_names"]]),
        variant_center=wp.array(local["variant_center"], dtype=wp.vec3, device=model.device),
        variant_radius=wp.array(local["variant_radius"], dtype=float, device=model.device),
        bodies_per_world=per_world,
        arm_q_start=arr(q_start[arm0]),
        arm_qd_start=arr(qd_start[arm0]),
        finger_q=arr(np.stack([q_start[j] for j in finger_joints], axis=1)),
        finger_qd=arr(np.stack([qd_start[j] for j in finger_joints], axis=1)),
        target_body=arr(target_bodies),
        target_q_start=arr(q_start[target_joint]),
        target_qd_start=arr(qd_start[target_joint]),
        prop_body=arr(local["prop"] + per_world * worlds if prop_joint is not None else np.full(world_count, -1)),
        prop_q_start=arr(q_start[prop_joint] if prop_joint is not None else np.full(world_count, -1)),
        prop_qd_start=arr(qd_start[prop_joint] if prop_joint is not None else np.full(world_count, -1)),
        occluder_body=arr(local["occluder"] + per_world * worlds),
        occluder_q_start=arr(q_start[occluder_joint]),
        occluder_qd_start=arr(qd_start[occluder_joint]),
        gripper_body=arr(template.body_label.index("/ur5e/robotiq_base") + per_world * worlds),
        site_shape=sites,
        target_shapes=arr(target_shapes),
        pad_shapes=arr(pads),
        arm_torque_limit=wp.array(torque, dtype=float, device=model.device),
        world_articulations=world_arts,
    )
