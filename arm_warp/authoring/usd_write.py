"""Writing UsdPhysics stages with ``usd-core``: bodies, colliders, render meshes, sites, materials and joints.

Shared by the robot stage (``robot_usd``) and the props (``props_usd``); both are run by ``scripts/build_assets.py``.
Poses are 4×4 numpy matrices; lengths in metres, masses in kilograms, angles in the units UsdPhysics fixes.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import trimesh
from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics, UsdShade, Vt
from scipy.spatial.transform import Rotation

from ..sim.robot_spec import CONTACT_GAP

SITE_RADIUS = 0.005
"""Radius of the sphere that marks a site in a viewer [m]; sites never collide."""
GREY = (0.75, 0.76, 0.78)


@dataclasses.dataclass
class Geom:
    """A mesh or primitive attached to a body (or static), with its pose in the body frame."""

    name: str
    pose: np.ndarray
    mesh: trimesh.Trimesh | None = None
    box: tuple[float, float, float] | None = None
    """Full extents [m] of a box."""
    sphere: float | None = None
    """Radius [m] of a sphere."""
    cylinder: tuple[float, float] | None = None
    """Radius and height [m] of a cylinder along the local z axis."""
    color: tuple[float, float, float] = GREY
    material: str | None = None
    """Prim path of the physics material bound to this collider."""
    mjc: dict[str, object] = dataclasses.field(default_factory=dict)
    """MuJoCo contact attributes (``solref``, ``solimp``, ``condim``, ``priority``) authored as ``mjc:*``."""


@dataclasses.dataclass
class Body:
    """A rigid body: its pose at the stage's reference configuration, mass properties and geometry."""

    name: str
    pose: np.ndarray
    """World pose at the reference configuration (4×4)."""
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    """3×3 inertia tensor about the centre of mass, in the body frame [kg·m²]."""
    visuals: list[Geom] = dataclasses.field(default_factory=list)
    collisions: list[Geom] = dataclasses.field(default_factory=list)
    sites: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    custom_data: dict[str, object] = dataclasses.field(default_factory=dict)
    """Written into the body prim's ``customData``; a key's ``:`` separates nested dictionaries."""


def tf(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    """4×4 pose from a translation [m] and roll-pitch-yaw angles [rad] (extrinsic x, y, z)."""
    out = np.eye(4)
    out[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    out[:3, 3] = xyz
    return out


def quat(rot: np.ndarray) -> Gf.Quatf:
    """USD quaternion of a rotation matrix, rounded so that the written files are stable across platforms."""
    x, y, z, w = np.round(Rotation.from_matrix(rot).as_quat(canonical=True), 9) + 0.0
    return Gf.Quatf(float(w), float(x), float(y), float(z))


def vec3(v) -> Gf.Vec3f:
    return Gf.Vec3f(*(np.round(np.asarray(v, dtype=float), 9) + 0.0).tolist())


def set_pose(prim: Usd.Prim, pose: np.ndarray) -> None:
    xf = UsdGeom.Xformable(prim)
    xf.ClearXformOpOrder()
    xf.AddTranslateOp().Set(Gf.Vec3d(*(np.round(pose[:3, 3], 9) + 0.0).tolist()))
    xf.AddOrientOp().Set(quat(pose[:3, :3]))


def new_stage(path: str, default_prim: str, doc: str) -> tuple[Usd.Stage, Usd.Prim]:
    """A new Z-up, metre, kilogram stage at ``path`` (replacing any old file) with an Xform as default prim."""
    if os.path.exists(path):
        os.remove(path)
    stage = Usd.Stage.CreateNew(path)
    set_stage_units(stage)
    root = UsdGeom.Xform.Define(stage, default_prim).GetPrim()
    stage.SetDefaultPrim(root)
    root.SetDocumentation(doc)
    return stage, root


def set_stage_units(stage: Usd.Stage) -> None:
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)


def define_material(stage: Usd.Stage, path: str, friction: float, *, density: float | None = None) -> str:
    """A UsdPhysics material (static = dynamic friction, no restitution); returns its path."""
    material = UsdShade.Material.Define(stage, path)
    physics = UsdPhysics.MaterialAPI.Apply(material.GetPrim())
    physics.CreateStaticFrictionAttr(float(friction))
    physics.CreateDynamicFrictionAttr(float(friction))
    physics.CreateRestitutionAttr(0.0)
    if density is not None:
        physics.CreateDensityAttr(float(density))
    return path


def write_mesh(stage: Usd.Stage, path: str, mesh: trimesh.Trimesh) -> UsdGeom.Mesh:
    usd_mesh = UsdGeom.Mesh.Define(stage, path)
    usd_mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(mesh.vertices, dtype=np.float32)))
    usd_mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(mesh.faces), 3, dtype=np.int32)))
    usd_mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(mesh.faces, dtype=np.int32).ravel()))
    usd_mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    return usd_mesh


def write_geom(stage: Usd.Stage, path: str, geom: Geom) -> Usd.Prim:
    """Define the geometric prim of ``geom`` at ``path`` with its pose and display colour."""
    if geom.mesh is not None:
        gprim = write_mesh(stage, path, geom.mesh)
    elif geom.box is not None:
        gprim = UsdGeom.Cube.Define(stage, path)
        gprim.CreateSizeAttr(1.0)
    elif geom.cylinder is not None:
        gprim = UsdGeom.Cylinder.Define(stage, path)
        gprim.CreateRadiusAttr(float(geom.cylinder[0]))
        gprim.CreateHeightAttr(float(geom.cylinder[1]))
        gprim.CreateAxisAttr(UsdGeom.Tokens.z)
    else:
        gprim = UsdGeom.Sphere.Define(stage, path)
        gprim.CreateRadiusAttr(geom.sphere)
    prim = gprim.GetPrim()
    set_pose(prim, geom.pose)
    if geom.box is not None:
        UsdGeom.Xformable(prim).AddScaleOp().Set(Gf.Vec3f(*geom.box))
    gprim.CreateDisplayColorAttr([Gf.Vec3f(*geom.color)])
    return prim


def write_collider(stage: Usd.Stage, path: str, geom: Geom, *, massless: bool) -> Usd.Prim:
    """A collider: the geometry with CollisionAPI, Newton's contact gap, its material and MuJoCo attributes.

    ``massless`` colliders contribute no mass (density 0), for bodies whose MassAPI is authoritative.
    """
    prim = write_geom(stage, path, geom)
    UsdGeom.Imageable(prim).CreatePurposeAttr(UsdGeom.Tokens.guide)
    UsdPhysics.CollisionAPI.Apply(prim)
    prim.ApplyAPI("NewtonCollisionAPI")
    prim.CreateAttribute("newton:contactGap", Sdf.ValueTypeNames.Float).Set(CONTACT_GAP)
    if massless:
        UsdPhysics.MassAPI.Apply(prim).CreateDensityAttr(0.0)
    if geom.mesh is not None:
        UsdPhysics.MeshCollisionAPI.Apply(prim).CreateApproximationAttr(UsdPhysics.Tokens.convexHull)
    if geom.material is not None:
        UsdShade.MaterialBindingAPI.Apply(prim).Bind(
            UsdShade.Material(stage.GetPrimAtPath(geom.material)), materialPurpose="physics"
        )
    for key, value in geom.mjc.items():
        if key == "solref":
            prim.CreateAttribute("mjc:solref", Sdf.ValueTypeNames.Float2).Set(Gf.Vec2f(*value))
        elif key == "solimp":
            prim.CreateAttribute("mjc:solimp", Sdf.ValueTypeNames.FloatArray).Set(list(value))
        else:
            prim.CreateAttribute(f"mjc:{key}", Sdf.ValueTypeNames.Int).Set(int(value))
    return prim


def write_site(stage: Usd.Stage, path: str, pose: np.ndarray) -> Usd.Prim:
    """A Newton site: Newton loads it from a geometric prim; the sphere's size is only what a viewer draws."""
    site = UsdGeom.Sphere.Define(stage, path)
    site.CreateRadiusAttr(SITE_RADIUS)
    site.CreatePurposeAttr(UsdGeom.Tokens.guide)
    set_pose(site.GetPrim(), pose)
    site.GetPrim().ApplyAPI("NewtonSiteAPI")
    return site.GetPrim()


def write_body(stage: Usd.Stage, path: str, body: Body, *, mesh_stage: Usd.Stage | None = None) -> Usd.Prim:
    """A rigid body with authoritative mass properties, its colliders, render meshes and sites.

    Render meshes go to ``mesh_stage`` (a binary sublayer) when given, which keeps a physics layer readable.
    """
    prim = UsdGeom.Xform.Define(stage, path).GetPrim()
    set_pose(prim, body.pose)
    UsdPhysics.RigidBodyAPI.Apply(prim)
    mass = UsdPhysics.MassAPI.Apply(prim)
    mass.CreateMassAttr(float(body.mass))
    mass.CreateCenterOfMassAttr(vec3(body.com))
    principal, axes = np.linalg.eigh(body.inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    mass.CreateDiagonalInertiaAttr(vec3(principal))
    mass.CreatePrincipalAxesAttr(quat(axes))
    for key, value in body.custom_data.items():
        prim.SetCustomDataByKey(key, value)
    for geom in body.collisions:
        write_collider(stage, f"{path}/collisions/{geom.name}", geom, massless=True)
    target = mesh_stage if mesh_stage is not None else stage
    for geom in body.visuals:
        for ancestor in Sdf.Path(f"{path}/visuals").GetPrefixes():
            target.OverridePrim(ancestor)
        write_geom(target, f"{path}/visuals/{geom.name}", geom)
    for name, pose in body.sites.items():
        write_site(stage, f"{path}/{name}", pose)
    return prim


def write_joint(stage: Usd.Stage, root: str, spec: dict) -> Usd.Prim:
    """A joint from a spec: ``name``, ``type`` (revolute, prismatic, fixed), ``body0`` (omit for the world),
    ``body1``, ``local0``/``local1`` poses, and for moving joints ``axis``, ``limits`` and optionally a drive
    (``max_force``, ``stiffness``, ``damping``), ``velocity_limit``, ``armature`` and ``passive_damping`` (viscous
    joint damping, which acts even when the drive saturates)."""
    path = f"{root}/joints/{spec['name']}"
    kind = spec["type"]
    joint = {
        "revolute": UsdPhysics.RevoluteJoint,
        "prismatic": UsdPhysics.PrismaticJoint,
        "fixed": UsdPhysics.FixedJoint,
    }[kind].Define(stage, path)
    if spec.get("body0"):
        joint.CreateBody0Rel().SetTargets([Sdf.Path(f"{root}/{spec['body0']}")])
    joint.CreateBody1Rel().SetTargets([Sdf.Path(f"{root}/{spec['body1']}")])
    for i, key in ((0, "local0"), (1, "local1")):
        pose = spec[key]
        getattr(joint, f"CreateLocalPos{i}Attr")(vec3(pose[:3, 3]))
        getattr(joint, f"CreateLocalRot{i}Attr")(quat(pose[:3, :3]))
    prim = joint.GetPrim()
    if kind == "fixed":
        return prim
    joint.CreateAxisAttr(spec["axis"])
    joint.CreateLowerLimitAttr(float(spec["limits"][0]))
    joint.CreateUpperLimitAttr(float(spec["limits"][1]))
    if "max_force" in spec:
        drive = UsdPhysics.DriveAPI.Apply(prim, "angular" if kind == "revolute" else "linear")
        drive.CreateTypeAttr("force")
        drive.CreateStiffnessAttr(float(spec.get("stiffness", 0.0)))
        drive.CreateDampingAttr(float(spec.get("damping", 0.0)))
        drive.CreateTargetVelocityAttr(0.0)
        drive.CreateMaxForceAttr(float(spec["max_force"]))
    if "velocity_limit" in spec or "armature" in spec or "passive_damping" in spec:
        prim.ApplyAPI("NewtonJointAPI")
    if "passive_damping" in spec:
        prim.CreateAttribute("newton:damping", Sdf.ValueTypeNames.Float).Set(float(spec["passive_damping"]))
    if "velocity_limit" in spec:
        prim.CreateAttribute("newton:velocityLimit", Sdf.ValueTypeNames.Float).Set(float(spec["velocity_limit"]))
    if "armature" in spec:
        prim.CreateAttribute("newton:armature", Sdf.ValueTypeNames.Float).Set(float(spec["armature"]))
    return prim
