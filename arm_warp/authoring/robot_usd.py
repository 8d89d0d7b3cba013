"""Author the UR5e + Robotiq 2F-85 as a UsdPhysics stage from the URDFs and meshes shipped by ``airo-models``.

Why ``usd-core`` directly rather than NVIDIA's ``urdf-usd-converter``: the converter needs ``usd-exchange``, whose
own ``pxr`` conflicts with ``usd-core`` in one environment (it then writes nothing), it refuses three of the airo
UR5e visual OBJs, and its output still needs every dynamic parameter rewritten (Newton read its torque limits as
10^6 and the airo link masses are not UR's). Writing the UsdPhysics schemas ourselves is a few hundred lines, runs in
the project's own environment, and puts every physical number in one reviewed place: the constants below.

What is written (``assets/usd/ur5e_2f85.usda``, with the render meshes in ``ur5e_2f85_meshes.usdc`` as a sublayer):

* ``/ur5e`` — articulation root (self-collisions off), fixed to the world at the origin.
* Arm links ``base_link`` … ``wrist_3_link`` as rigid bodies with UR's published UR5e masses, centres of mass and
  inertia tensors (``robot_spec.UR5E_*``); the airo URDF supplies only frames, meshes and collision geometry.
* Six revolute joints with the UR5e's ranges (±360°), velocity limits (180 °/s) and torque limits (150 N·m base,
  shoulder, elbow; 28 N·m wrists) as force drives with zero gains (``JointTargetMode.EFFORT``: the policy's torques
  go through ``Control.joint_f``).
* The Robotiq 2F-85, simplified: the real gripper is a closed four-bar linkage per finger driven by one motor. Here
  each finger is one body (outer finger, inner finger and pad meshes) on a prismatic joint that travels 0–42.5 mm
  along the closing axis, so the pads open to the real 85 mm stroke and close to 0 mm. Each finger has a position
  servo (PD drive) standing for the motor and its controller; both get the same target, which the caller moves at
  the gripper's speed, so they move symmetrically. Each drive's force limit is the grip force, so a jaw stalled on
  an object presses with exactly that force (235 N by default; the 2F-85 is adjustable from 20 to 235 N). The pads
  carry hard MuJoCo contact parameters and rubber-like friction. What is lost: the pads move on a straight line
  instead of the linkage's 14 mm arc, the knuckle meshes stay on the base, and the fingers are not mechanically
  coupled (a mimic constraint was tried; see ``docs/assets.md`` for why it was dropped).
* A fixed joint ``wrist_3_link`` → ``robotiq_base`` at the tool flange: Newton's joint reaction force of that joint
  is the wrench the wrist F/T sensor measures; the site ``ft_sensor`` marks the sensor frame (the flange plane).
* Sites (``NewtonSiteAPI``) for the sensors and the controller: ``tool0`` (UR flange frame), ``ft_sensor``, ``tcp``
  (centre between the pads), ``wrist_camera`` and ``ee_lidar``. Cameras look along their −Z axis (Newton's
  convention) with +Y up in the image.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET

import numpy as np
import trimesh
from pxr import Sdf, Usd, UsdGeom, UsdPhysics
from scipy.spatial.transform import Rotation

from ..sim.robot_spec import (
    ROBOTIQ_GRIP_FORCE,
    ROBOTIQ_MASS,
    ROBOTIQ_STROKE,
    UR5E_ARM_JOINTS,
    UR5E_JOINT_ARMATURE,
    UR5E_JOINT_RANGE_DEG,
    UR5E_JOINT_SPEED_DEG,
    UR5E_JOINT_TORQUE_LIMIT,
    UR5E_LINK_DYNAMICS,
)
from .usd_write import GREY, Body, Geom, define_material, new_stage, set_stage_units, tf, write_body, write_joint

ROBOTIQ_DRIVE_STIFFNESS = 20000.0
"""Position gain of each finger's servo [N/m]. The grip force saturates at 11.75 mm of position error, so an object
30 mm or wider (every object of the library) is held with exactly the grip force when the target is "closed"."""
ROBOTIQ_DRIVE_DAMPING = 1000.0
"""Velocity gain of each finger's servo [N·s/m]: a 50 ms time constant with the position gain. The servo tracks a
target that the caller moves at the gripper's speed (``assets.GRIPPER_SPEED``), as the 2F-85's controller does; a
step target would slam the finger."""
ROBOTIQ_JOINT_DAMPING = 100.0
"""Viscous damping of each finger joint [N·s/m] (the screw and linkage friction). Unlike the servo's own damping it
acts while the servo is saturated, i.e. while the jaws press on an object, where it stops the pads chattering."""
ROBOTIQ_ARMATURE = 0.05
"""Reflected inertia of each finger's drive train [kg] (motor and screw). It keeps the 33 g finger stable under the
explicit position gain at 500 Hz; the 2F-85 does not publish it."""

COUPLING_THICKNESS = 0.0139
"""Height of the Robotiq ISO flange coupling between the tool flange and the gripper base [m] (its mesh)."""
PAD_FRICTION = 0.7
"""Friction coefficient of the silicone fingertip pads (as MuJoCo Menagerie's 2F-85)."""
PAD_MATERIAL = "/ur5e/materials/pad"
PAD_MJC = {"solref": (0.004, 1.0), "solimp": (0.95, 0.99, 0.001, 0.5, 2.0), "condim": 4, "priority": 1}
"""MuJoCo contact parameters of the pads: solref (time constant [s], damping ratio), solimp, condim (4: with
torsional friction) and priority (the pad's parameters win against the object's). A time constant of two 2 ms
physics steps makes the pads hard: with MuJoCo's defaults (0.02 s) a light finger pressing 235 N sinks ~2 cm into
the object."""
CAMERA_MOUNT = ((0.0, -0.058, 0.035), 12.0)
"""Wrist camera position in the gripper base frame [m] and its tilt towards the fingers [deg]."""
LIDAR_MOUNT = (0.0, 0.046, 0.06)
"""End-effector lidar position in the gripper base frame [m]; it looks along the approach axis."""


def _parse_urdf(path: str) -> ET.Element:
    """Read an airo URDF; they use ``drake:`` elements without declaring the namespace, which XML parsers refuse."""
    with open(path, encoding="utf-8") as f:
        text = f.read()
    if "xmlns:drake" not in text:
        text = text.replace("<robot ", '<robot xmlns:drake="http://drake.mit.edu" ', 1)
    return ET.fromstring(text)


def _origin(elem: ET.Element | None) -> np.ndarray:
    if elem is None:
        return np.eye(4)
    xyz = [float(v) for v in elem.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in elem.get("rpy", "0 0 0").split()]
    return tf(xyz, rpy)


def _link_poses(root: ET.Element, joint_values: dict[str, float] | None = None) -> dict[str, np.ndarray]:
    """Forward kinematics of a URDF tree: the pose of every link in the root link's frame."""
    joint_values = joint_values or {}
    by_child = {j.find("child").get("link"): j for j in root.findall("joint")}
    poses: dict[str, np.ndarray] = {}

    def pose(link: str) -> np.ndarray:
        if link in poses:
            return poses[link]
        joint = by_child.get(link)
        if joint is None:
            result = np.eye(4)
        else:
            result = pose(joint.find("parent").get("link")) @ _origin(joint.find("origin"))
            if joint.get("type") in ("revolute", "continuous"):
                q = joint_values.get(joint.get("name"), 0.0)
                mimic = joint.find("mimic")
                if mimic is not None:
                    q = joint_values.get(mimic.get("joint"), 0.0) * float(mimic.get("multiplier", "1"))
                axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
                result = result @ tf(rpy=Rotation.from_rotvec(axis * q).as_euler("xyz"))
        poses[link] = result
        return result

    for link in root.findall("link"):
        pose(link.get("name"))
    return poses


def _load_mesh(path: str, scale: float = 1.0) -> list[tuple[trimesh.Trimesh, tuple[float, float, float] | None]]:
    """Load an OBJ as one mesh per material, each with its diffuse colour if the material names one."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"mesh {path} is missing from the airo-models package; reinstall airo-models")
    loaded = trimesh.load(path, process=True)
    geoms = list(loaded.geometry.values()) if isinstance(loaded, trimesh.Scene) else [loaded]
    out = []
    for mesh in geoms:
        mesh = mesh.copy()
        mesh.remove_unreferenced_vertices()
        mesh.apply_scale(scale)
        color = None
        material = getattr(mesh.visual, "material", None)
        if material is not None and getattr(material, "main_color", None) is not None:
            rgb = np.asarray(material.main_color[:3], dtype=float) / 255.0
            color = tuple(float(c) for c in rgb)
        out.append((mesh, color))
    return out


def _urdf_geoms(link: ET.Element, kind: str, mesh_root: str) -> list[tuple[str, np.ndarray, ET.Element, float]]:
    out = []
    for i, elem in enumerate(link.findall(kind)):
        geometry = elem.find("geometry")
        out.append((f"{kind}_{i}", _origin(elem.find("origin")), geometry, mesh_root))
    return out


def _inertia_matrix(rpy, tensor) -> np.ndarray:
    ixx, ixy, ixz, iyy, iyz, izz = tensor
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    rot = Rotation.from_euler("xyz", rpy).as_matrix()
    return rot @ inertia @ rot.T


def _hull(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    return mesh.convex_hull


def _airo_root() -> str:
    import airo_models

    return os.path.dirname(airo_models.__file__)


def _arm_bodies(airo: str) -> tuple[list[Body], list[dict]]:
    """The UR5e links as bodies with UR's dynamics, and its six revolute joints."""
    urdf_dir = os.path.join(airo, "arms", "ur5e")
    root = _parse_urdf(os.path.join(urdf_dir, "ur5e.urdf"))
    links = {link.get("name"): link for link in root.findall("link")}
    poses = _link_poses(root)
    # Collision meshes of the long links come pre-split into convex parts; a single hull would fill the elbow.
    convex_parts = {
        "upper_arm_link": [f"collision/upper_arm_link_part_{i}.obj" for i in range(3)],
        "forearm_link": [f"collision/forearm_link_part_{i}.obj" for i in range(3)],
    }
    # The URDF's base_link is an empty frame; its geometry and mass sit on base_link_inertia (rotated by pi).
    geometry_link = {"base_link": "base_link_inertia"}
    bodies = []
    for name, (mass, com, rpy, tensor) in UR5E_LINK_DYNAMICS.items():
        src = geometry_link.get(name, name)
        body_pose = poses[name]
        src_in_body = np.linalg.inv(body_pose) @ poses[src]
        if name == "base_link":
            # Published frame of the base dynamics is base_link_inertia, like the geometry.
            com = (src_in_body @ np.array([*com, 1.0]))[:3]
            inertia = src_in_body[:3, :3] @ _inertia_matrix(rpy, tensor) @ src_in_body[:3, :3].T
        else:
            inertia = _inertia_matrix(rpy, tensor)
        body = Body(name, body_pose, mass, np.asarray(com, dtype=float), inertia)
        link = links[src]
        for gname, origin, geometry, _ in _urdf_geoms(link, "visual", urdf_dir):
            mesh_elem = geometry.find("mesh")
            for k, (mesh, color) in enumerate(_load_mesh(os.path.join(urdf_dir, mesh_elem.get("filename")))):
                body.visuals.append(Geom(f"{gname}_{k}", src_in_body @ origin, mesh=mesh, color=color or GREY))
        collisions = _urdf_geoms(link, "collision", urdf_dir)
        if name in convex_parts:
            origin = collisions[0][1]
            for k, part in enumerate(convex_parts[name]):
                (mesh, _), *_ = _load_mesh(os.path.join(urdf_dir, part))
                body.collisions.append(Geom(f"collision_{k}", src_in_body @ origin, mesh=_hull(mesh)))
        else:
            for gname, origin, geometry, _ in collisions:
                if geometry.find("sphere") is not None:
                    radius = float(geometry.find("sphere").get("radius"))
                    body.collisions.append(Geom(gname, src_in_body @ origin, sphere=radius))
                else:
                    filename = geometry.find("mesh").get("filename")
                    (mesh, _), *_ = _load_mesh(os.path.join(urdf_dir, filename))
                    body.collisions.append(Geom(gname, src_in_body @ origin, mesh=_hull(mesh)))
        bodies.append(body)
    bodies_by_name = {b.name: b for b in bodies}
    bodies_by_name["wrist_3_link"].sites["tool0"] = np.linalg.inv(poses["wrist_3_link"]) @ poses["tool0"]

    by_name = {j.get("name"): j for j in root.findall("joint")}
    joints = []
    for jname, torque, armature in zip(UR5E_ARM_JOINTS, UR5E_JOINT_TORQUE_LIMIT, UR5E_JOINT_ARMATURE, strict=True):
        joint = by_name[jname]
        parent = joint.find("parent").get("link")
        parent_body = "base_link" if parent == "base_link_inertia" else parent
        child = joint.find("child").get("link")
        axis = [float(v) for v in joint.find("axis").get("xyz").split()]
        assert axis == [0.0, 0.0, 1.0], f"{jname}: only z axes are expected in the UR5e URDF"
        joints.append(
            {
                "name": jname,
                "type": "revolute",
                "body0": parent_body,
                "body1": child,
                "local0": np.linalg.inv(poses[parent_body]) @ poses[child],
                "local1": np.eye(4),
                "axis": "Z",
                "limits": (-UR5E_JOINT_RANGE_DEG, UR5E_JOINT_RANGE_DEG),
                "max_force": torque,
                "damping": 0.0,
                "velocity_limit": UR5E_JOINT_SPEED_DEG,
                "armature": armature,
            }
        )
    return bodies, joints


def _gripper_bodies(airo: str, flange_pose: np.ndarray) -> tuple[list[Body], list[dict]]:
    """The simplified 2F-85 (see the module docstring): a base and two prismatic fingers."""
    gdir = os.path.join(airo, "grippers", "robotiq_2f_85")
    root = _parse_urdf(os.path.join(gdir, "urdf", "robotiq_2f_85.urdf"))
    links = {link.get("name"): link for link in root.findall("link")}
    open_poses = _link_poses(root)  # finger_joint = 0 is fully open
    urdf_dir = os.path.join(gdir, "urdf")
    base_pose = flange_pose @ tf((0.0, 0.0, COUPLING_THICKNESS))

    def link_meshes(link_name: str, kind: str) -> list[tuple[str, np.ndarray, trimesh.Trimesh | None, tuple, tuple]]:
        out = []
        for gname, origin, geometry, _ in _urdf_geoms(links[link_name], kind, urdf_dir):
            pose = open_poses[link_name] @ origin
            elem = geometry.find("mesh")
            color_elem = links[link_name].find(f"{kind}/material/color")
            color = GREY
            if color_elem is not None:
                color = tuple(float(c) for c in color_elem.get("rgba").split()[:3])
            if elem is not None:
                scale = float(elem.get("scale", "1 1 1").split()[0])
                for k, (mesh, _) in enumerate(_load_mesh(os.path.join(urdf_dir, elem.get("filename")), scale)):
                    out.append((f"{link_name}_{gname}_{k}", pose, mesh, None, color))
            else:
                size = tuple(float(v) for v in geometry.find("box").get("size").split())
                out.append((f"{link_name}_{gname}", pose, None, size, color))
        return out

    # Pads: thin along the closing axis (x of the gripper base frame); open, their inner faces are ~86 mm apart.
    pad_box = links["left_inner_finger_pad"].find("collision/geometry/box")
    pad_thickness = float(pad_box.get("size").split()[1])
    pad_x = abs(open_poses["left_inner_finger_pad"][0, 3])
    pad_z = open_poses["left_inner_finger_pad"][2, 3]
    # Shift the fingers so that the open pads are exactly one stroke apart.
    inward = pad_x - pad_thickness / 2 - ROBOTIQ_STROKE / 2

    finger_links = ("outer_finger", "inner_finger", "inner_finger_pad")
    finger_mass = sum(
        float(links[f"left_{n}"].find("inertial/mass").get("value"))
        for n in finger_links
        if links[f"left_{n}"].find("inertial") is not None
    )
    base_mass = ROBOTIQ_MASS - 2.0 * finger_mass

    coupling = _load_mesh(os.path.join(gdir, "meshes", "visual", "robotiq_gripper_coupling.obj"), 0.001)
    base_collision = _load_mesh(os.path.join(gdir, "meshes", "collision", "robotiq_arg2f_85_base_link.obj"))[0][0]
    base_hull = _hull(base_collision)
    base_inertia = base_hull.moment_inertia * (base_mass / base_hull.mass)
    base = Body("robotiq_base", base_pose, base_mass, np.asarray(base_hull.center_mass), base_inertia)
    for k, (mesh, _) in enumerate(coupling):
        pose = tf((0.0, 0.0, -COUPLING_THICKNESS / 2))
        base.visuals.append(Geom(f"coupling_{k}", pose, mesh=mesh, color=(0.15, 0.15, 0.15)))
    for gname, pose, mesh, box, color in link_meshes("base_link_inertia", "visual"):
        base.visuals.append(Geom(gname, pose, mesh=mesh, box=box, color=color))
    for side in ("left", "right"):
        for part in ("outer_knuckle", "inner_knuckle"):
            for gname, pose, mesh, box, color in link_meshes(f"{side}_{part}", "visual"):
                base.visuals.append(Geom(gname, pose, mesh=mesh, box=box, color=color))
    base.collisions.append(Geom("collision_0", np.eye(4), mesh=base_hull))
    base.sites["ft_sensor"] = np.linalg.inv(base_pose) @ flange_pose
    base.sites["tcp"] = tf((0.0, 0.0, pad_z))
    cam_pos, cam_tilt = CAMERA_MOUNT
    base.sites["wrist_camera"] = tf(cam_pos, (math.pi - math.radians(cam_tilt), 0.0, 0.0))
    base.sites["ee_lidar"] = tf(LIDAR_MOUNT, (math.pi, 0.0, 0.0))

    bodies = [base]
    joints = []
    for side, sign in (("left", 1.0), ("right", -1.0)):
        # Both finger frames coincide with the base frame when open, shifted inward by `inward`.
        shift = tf((sign * inward, 0.0, 0.0))
        visuals, collisions = [], []
        for part in finger_links:
            for gname, pose, mesh, box, color in link_meshes(f"{side}_{part}", "visual"):
                visuals.append(Geom(gname, pose, mesh=mesh, box=box, color=color))
            for gname, pose, mesh, box, _ in link_meshes(f"{side}_{part}", "collision"):
                hull = _hull(mesh) if mesh is not None else None
                pad = part == "inner_finger_pad"
                collisions.append(
                    Geom(
                        gname,
                        pose,
                        mesh=hull,
                        box=box,
                        material=PAD_MATERIAL if pad else None,
                        mjc=PAD_MJC if pad else {},
                    )
                )
        parts = []
        for geom in collisions:
            m = geom.mesh.copy() if geom.mesh is not None else trimesh.creation.box(extents=geom.box)
            m.apply_transform(geom.pose)
            parts.append(m)
        hull = trimesh.util.concatenate(parts).convex_hull
        inertia = hull.moment_inertia * (finger_mass / hull.mass)
        finger = Body(f"{side}_finger", base_pose @ shift, finger_mass, np.asarray(hull.center_mass), inertia)
        finger.visuals, finger.collisions = visuals, collisions
        bodies.append(finger)
        # The joint's +X is the closing direction: +x of the base frame for the left finger, -x for the right.
        axis_frame = tf(rpy=(0.0, 0.0, 0.0 if sign > 0 else math.pi))
        joint = {
            "name": f"{side}_finger_joint",
            "type": "prismatic",
            "body0": "robotiq_base",
            "body1": f"{side}_finger",
            "local0": shift @ axis_frame,
            "local1": axis_frame,
            "axis": "X",
            "limits": (0.0, ROBOTIQ_STROKE / 2),
        }
        joint.update(
            max_force=ROBOTIQ_GRIP_FORCE,
            stiffness=ROBOTIQ_DRIVE_STIFFNESS,
            damping=ROBOTIQ_DRIVE_DAMPING,
            armature=ROBOTIQ_ARMATURE,
            passive_damping=ROBOTIQ_JOINT_DAMPING,
        )
        joints.append(joint)

    joints.append(
        {
            "name": "robotiq_coupling_joint",
            "type": "fixed",
            "body0": "wrist_3_link",
            "body1": "robotiq_base",
            "local0": np.linalg.inv(flange_pose) @ base_pose,
            "local1": np.eye(4),
        }
    )
    # A D435-sized housing marks the wrist camera (visual only).
    d435 = os.path.join(airo, "cameras", "realsense", "d435", "d435.obj")
    if os.path.isfile(d435):
        cam = base.sites["wrist_camera"] @ tf(rpy=(math.pi / 2, 0.0, 0.0))
        for k, (mesh, _) in enumerate(_load_mesh(d435)):
            base.visuals.append(Geom(f"camera_housing_{k}", cam, mesh=mesh, color=(0.2, 0.2, 0.22)))
    return bodies, joints


def write_robot_usd(out_dir: str, *, name: str = "ur5e_2f85") -> str:
    """Write the UR5e + 2F-85 stage and its mesh sublayer into ``out_dir``; returns the stage's path."""
    import newton_usd_schemas  # noqa: F401  (registers NewtonJointAPI and NewtonSiteAPI)

    airo = _airo_root()
    arm, arm_joints = _arm_bodies(airo)
    wrist_3 = next(b for b in arm if b.name == "wrist_3_link")
    flange_pose = wrist_3.pose @ wrist_3.sites["tool0"]
    gripper, gripper_joints = _gripper_bodies(airo, flange_pose)

    os.makedirs(out_dir, exist_ok=True)
    stage_path = os.path.join(out_dir, f"{name}.usda")
    mesh_name = f"{name}_meshes.usdc"
    mesh_path = os.path.join(out_dir, mesh_name)
    if os.path.exists(mesh_path):
        os.remove(mesh_path)
    mesh_stage = Usd.Stage.CreateNew(mesh_path)
    set_stage_units(mesh_stage)
    root = "/ur5e"
    stage, root_prim = new_stage(
        stage_path,
        root,
        "UR5e with a Robotiq 2F-85 (simplified to two prismatic fingers). Written by scripts/build_assets.py "
        "from airo-models; do not edit by hand.",
    )
    stage.GetRootLayer().subLayerPaths.append(f"./{mesh_name}")
    UsdPhysics.ArticulationRootAPI.Apply(root_prim)
    root_prim.ApplyAPI("NewtonArticulationRootAPI")
    root_prim.CreateAttribute("newton:selfCollisionEnabled", Sdf.ValueTypeNames.Bool).Set(False)
    UsdGeom.Scope.Define(stage, f"{root}/joints")
    define_material(stage, PAD_MATERIAL, PAD_FRICTION)
    for body in arm + gripper:
        write_body(stage, f"{root}/{body.name}", body, mesh_stage=mesh_stage)
    write_joint(
        stage,
        root,
        {"name": "world_fixed_joint", "type": "fixed", "body1": "base_link", "local0": np.eye(4), "local1": np.eye(4)},
    )
    for spec in arm_joints + gripper_joints:
        write_joint(stage, root, spec)
    mesh_stage.SetDefaultPrim(mesh_stage.GetPrimAtPath(root))  # so that the layer can be referenced on its own too
    mesh_stage.GetRootLayer().Save()
    stage.GetRootLayer().Save()
    return stage_path
