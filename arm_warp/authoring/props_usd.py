"""Author the task props as UsdPhysics stages: workbench, object library, pegs, container, slotted base, occluder.

Written by ``scripts/build_assets.py`` next to the robot stage and committed. Frames: the robot's base sits at the
origin of its world, Z up, X pointing over the bench; the bench top is the plane z = 0.

* ``workbench.usda`` — a static bench top (1.2 × 1.2 × 0.04 m, its top face at z = 0) and visual legs.
* ``objects.usda`` — the object library of the method's §2.6, one rigid body per object under ``/objects``:
  9 cubes (side 30–80 mm), 8 cylinders (radius 20–50 mm, height 50–120 mm) and 8 irregular convex polyhedra
  (seeded random hulls). Each object is authored at rest: a cube on a face, a cylinder on its end or, wider than
  the gripper's 85 mm stroke, on its side (so that its length, not its diameter, is grasped), a polyhedron on the
  face of its hull with the largest tipping angle (``rest_pose``). The body's frame sits on the bench below the
  centre of mass, so that placing the frame on the bench at any yaw puts the object at rest on it; the body prim's
  ``customData`` records the rest (``arm_warp:rest``: the centre of mass's height and the tipping angle). The
  materials metal, plastic and wood (``MATERIALS``) carry density and friction; each object is authored in one of
  them, and the environment redraws the material on reset.
* ``pegs.usda`` — the assembly pegs (square and round, 30 mm, 80 mm long) as bodies under ``/pegs``.
* ``slotted_base.usda`` — a block with one slot per peg shape, a few millimetres wider than the peg
  (``SLOT_CLEARANCE``), built from convex boxes (the round slot is a ring of them).
* ``container.usda`` — an open box for the place task.
* ``occluder.usda`` — a thin dark panel that moves through the wrist camera's view; it collides with nothing.

The base, container and occluder are authored as plain rigid bodies; the scene makes them kinematic.
"""

from __future__ import annotations

import math
import os

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from ..sim.prop_spec import (
    BASE_SIZE,
    BENCH_CENTER_X,
    BENCH_FRICTION,
    BENCH_SIZE,
    CONTAINER_INNER,
    CONTAINER_WALL,
    CUBE_SIDES,
    CYLINDERS,
    MATERIALS,
    OCCLUDER_SIZE,
    PEG_LENGTH,
    PEGS,
    SLOT_CLEARANCE,
    SLOT_DEPTH,
    SLOT_OFFSETS,
)
from ..sim.robot_spec import ROBOTIQ_STROKE as STROKE
from ..sim.target_geometry import CLOSING_ANGLES, closing_widths
from .usd_write import Body, Geom, define_material, new_stage, tf, write_body, write_collider, write_geom

POLYHEDRON_COUNT = 8
POLYHEDRON_SEED = 2024
"""Seed of the random hulls of the polyhedra."""


def _box_inertia(mass: float, size) -> np.ndarray:
    x, y, z = size
    return mass / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])


def _solid_body(name: str, geoms: list[Geom], density: float) -> Body:
    """A body whose mass properties are those of its colliders at ``density``; visuals mirror the colliders."""
    parts = []
    for g in geoms:
        if g.mesh is not None:
            m = g.mesh.copy()
        elif g.box is not None:
            m = trimesh.creation.box(extents=g.box)
        else:
            m = trimesh.creation.cylinder(radius=g.cylinder[0], height=g.cylinder[1], sections=64)
        m.apply_transform(g.pose)
        parts.append(m)
    mass = 0.0
    for p in parts:
        p.density = density
        mass += p.mass
    com = sum(p.center_mass * p.mass for p in parts) / mass
    inertia = np.zeros((3, 3))
    for p in parts:
        d = p.center_mass - com  # parallel-axis shift of each part to the common centre of mass
        inertia += p.moment_inertia + p.mass * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    visuals = [
        Geom(f"visual_{i}", g.pose, mesh=g.mesh, box=g.box, cylinder=g.cylinder, color=g.color)
        for i, g in enumerate(geoms)
    ]
    return Body(name, np.eye(4), mass, com, inertia, visuals=visuals, collisions=geoms)


def _polyhedra() -> list[trimesh.Trimesh]:
    """Irregular convex polyhedra: hulls of points drawn on random ellipsoids, narrow enough to grasp at rest."""
    rng = np.random.default_rng(POLYHEDRON_SEED)
    out = []
    while len(out) < POLYHEDRON_COUNT:
        semi = rng.uniform(0.018, 0.04, size=3)
        points = rng.normal(size=(int(rng.integers(10, 20)), 3))
        points = points / np.linalg.norm(points, axis=1, keepdims=True) * semi
        hull = trimesh.convex.convex_hull(points)
        rest = hull.copy().apply_transform(rest_pose(hull)[0])
        # Keep it graspable across its narrowest horizontal width at rest, and not a sliver.
        if closing_widths(rest.vertices)[0].min() > STROKE - 0.01 or rest.bounds[1, 2] < 0.025:
            continue
        out.append(hull)
    return out


def rest_pose(hull: trimesh.Trimesh) -> tuple[np.ndarray, float]:
    """The pose that sets the convex ``hull`` at rest on its most stable face, and that face's tipping angle [rad].

    A face of the hull is one it can rest on when its centre of mass projects inside it; the tilt that carries the
    centre of mass over the face's nearest edge, atan(m / h) (m the projection's distance to that edge, h the centre
    of mass's height over the face), is its tipping angle. The chosen face has the largest. The pose (4×4, applied
    to the hull's vertices) puts that face on z = 0 with the centre of mass above the origin, and turns the hull
    about z so that its narrowest horizontal width lies along x.
    """
    com, vertices = hull.center_mass, hull.vertices
    best_angle, best_normal = -1.0, None
    for normal in np.unique(np.round(hull.face_normals, 6), axis=0):
        normal = normal / np.linalg.norm(normal)
        height = vertices @ normal
        face = vertices[height > height.max() - 1e-6]
        if len(face) < 3:
            continue
        u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        basis = np.stack([u, np.cross(normal, u)], axis=1)
        edges = ConvexHull(face @ basis).equations  # n·x + d ≤ 0 inside
        margin = -(edges[:, :2] @ (com @ basis) + edges[:, 2]).max()
        angle = math.atan2(margin, height.max() - com @ normal)
        if margin > 0.0 and angle > best_angle:
            best_angle, best_normal = angle, normal
    assert best_normal is not None, "a convex hull always has a face its centre of mass projects into"
    pose = trimesh.geometry.align_vectors(best_normal, [0.0, 0.0, -1.0])
    turned = trimesh.transform_points(vertices, pose)
    yaw = CLOSING_ANGLES[int(np.argmin(closing_widths(turned)[0]))]
    pose = tf(rpy=(0.0, 0.0, -yaw)) @ pose
    centre = trimesh.transform_points(com[None], pose)[0]
    bottom = trimesh.transform_points(vertices, pose)[:, 2].min()
    return tf((-centre[0], -centre[1], -bottom)) @ pose, best_angle


def object_library() -> list[tuple[str, str, list[Geom], dict[str, float]]]:
    """The 25 objects as (name, default material, colliders in the body frame, rest); the frame is the bottom centre
    of the object at rest, below its centre of mass.

    ``rest`` holds ``comHeight``, the centre of mass's height over the bench at rest [m], and ``tippingAngle``, the
    tilt that carries it over the nearest edge of what the object stands on [rad]. A lying cylinder is also free to
    roll about its axis (a neutral equilibrium): at rest it stays where it is put.
    """
    names = list(MATERIALS)
    out = []
    for i, side in enumerate(CUBE_SIDES):
        material = names[i % 3]
        geoms = [Geom("collision_0", tf((0, 0, side / 2)), box=(side,) * 3)]
        out.append((f"cube_{round(side * 1000):02d}mm", material, geoms, _rest(side / 2, math.pi / 4)))
    for i, (radius, height) in enumerate(CYLINDERS):
        material = names[(i + 1) % 3]
        if 2 * radius > STROKE - 0.005:
            pose = tf((0.0, 0.0, radius), (math.pi / 2, 0.0, 0.0))  # lying on its side
            rest = _rest(radius, math.atan2(height / 2, radius))
        else:
            pose = tf((0.0, 0.0, height / 2))
            rest = _rest(height / 2, math.atan2(radius, height / 2))
        name = f"cylinder_r{round(radius * 1000)}_h{round(height * 1000)}"
        out.append((name, material, [Geom("collision_0", pose, cylinder=(radius, height))], rest))
    for i, hull in enumerate(_polyhedra()):
        pose, tipping = rest_pose(hull)
        rest = _rest(trimesh.transform_points(hull.center_mass[None], pose)[0, 2], tipping)
        out.append((f"polyhedron_{i}", names[(i + 2) % 3], [Geom("collision_0", pose, mesh=hull)], rest))
    for _, material, geoms, _ in out:
        for g in geoms:
            g.material = f"/objects/materials/{material}"
            g.color = MATERIALS[material][2]
    return out


def _rest(com_height: float, tipping_angle: float) -> dict[str, float]:
    return {"comHeight": round(float(com_height), 6), "tippingAngle": round(float(tipping_angle), 6)}


def _write_materials(stage, root: str) -> None:
    for name, (density, friction, _) in MATERIALS.items():
        define_material(stage, f"{root}/materials/{name}", friction, density=density)


def _write_bodies(path: str, root: str, doc: str, bodies: list[Body], material_root: str | None = None) -> str:
    stage, _ = new_stage(path, root, doc)
    if material_root is not None:
        _write_materials(stage, material_root)
    for body in bodies:
        write_body(stage, f"{root}/{body.name}", body)
    stage.GetRootLayer().Save()
    return path


def _ring_boxes(center_x: float, radius: float, depth: float, top: float, wall: float, count: int = 16) -> list:
    """Boxes standing on a circle: the wall of a round slot of inner radius ``radius``."""
    out = []
    chord = 2.0 * (radius + wall) * math.tan(math.pi / count) + 0.002
    for k in range(count):
        a = 2.0 * math.pi * k / count
        r = radius + wall / 2.0
        pose = tf((center_x + r * math.cos(a), r * math.sin(a), top - depth / 2.0), (0.0, 0.0, a))
        out.append((pose, (wall, chord, depth)))
    return out


def _slotted_base() -> Body:
    """A block with a square and a round slot, each ``SLOT_CLEARANCE`` wider than its peg, built from boxes."""
    bx, by, bz = BASE_SIZE
    floor = bz - SLOT_DEPTH
    colour = (0.3, 0.32, 0.36)
    boxes = [(tf((0.0, 0.0, floor / 2)), (bx, by, floor))]  # the floor under the slots
    top = bz
    # Around each slot: the block is cut into boxes that leave the slot's square (or ring) open.
    half = {name: PEGS[name] / 2 + SLOT_CLEARANCE for name in PEGS}
    sq_x, rd_x = SLOT_OFFSETS["square"], SLOT_OFFSETS["round"]
    outer = 0.022  # half-width of the cell around the round slot, filled by its ring
    # Solid spans along x between and beside the slot cells, full depth.
    spans = [(-bx / 2, sq_x - half["square"]), (sq_x + half["square"], rd_x - outer), (rd_x + outer, bx / 2)]
    for x0, x1 in spans:
        boxes.append((tf(((x0 + x1) / 2, 0.0, floor + SLOT_DEPTH / 2)), (x1 - x0, by, SLOT_DEPTH)))
    # In front of and behind the square slot.
    for sign in (-1.0, 1.0):
        w = by / 2 - half["square"]
        boxes.append(
            (tf((sq_x, sign * (half["square"] + w / 2), floor + SLOT_DEPTH / 2)), (2 * half["square"], w, SLOT_DEPTH))
        )
        w = by / 2 - outer
        boxes.append((tf((rd_x, sign * (outer + w / 2), floor + SLOT_DEPTH / 2)), (2 * outer, w, SLOT_DEPTH)))
    boxes += _ring_boxes(rd_x, half["round"], SLOT_DEPTH, top, outer - half["round"])
    geoms = [Geom(f"collision_{i}", pose, box=size, color=colour) for i, (pose, size) in enumerate(boxes)]
    body = _solid_body("slotted_base", geoms, 2700.0)
    for name, x in SLOT_OFFSETS.items():
        body.sites[f"slot_{name}"] = tf((x, 0.0, floor))  # the slot's bottom centre
    return body


def _container() -> Body:
    ix, iy, iz = CONTAINER_INNER
    t = CONTAINER_WALL
    colour = (0.2, 0.45, 0.7)
    boxes = [(tf((0.0, 0.0, t / 2)), (ix + 2 * t, iy + 2 * t, t))]
    for sign in (-1.0, 1.0):
        boxes.append((tf((sign * (ix + t) / 2, 0.0, t + iz / 2)), (t, iy + 2 * t, iz)))
        boxes.append((tf((0.0, sign * (iy + t) / 2, t + iz / 2)), (ix, t, iz)))
    geoms = [Geom(f"collision_{i}", pose, box=size, color=colour) for i, (pose, size) in enumerate(boxes)]
    body = _solid_body("container", geoms, 1050.0)
    body.sites["inside"] = tf((0.0, 0.0, t))  # the inner floor's centre
    return body


def write_props_usd(out_dir: str) -> list[str]:
    """Write every prop stage into ``out_dir``; returns their paths."""
    import newton_usd_schemas  # noqa: F401  (registers NewtonCollisionAPI and NewtonSiteAPI)

    os.makedirs(out_dir, exist_ok=True)
    written = []

    stage, _ = new_stage(
        os.path.join(out_dir, "workbench.usda"),
        "/workbench",
        "Static workbench; top face at z = 0. Written by scripts/build_assets.py.",
    )
    define_material(stage, "/workbench/materials/bench", BENCH_FRICTION)
    sx, sy, sz = BENCH_SIZE
    top = Geom(
        "top",
        tf((BENCH_CENTER_X, 0.0, -sz / 2)),
        box=BENCH_SIZE,
        color=(0.55, 0.45, 0.35),
        material="/workbench/materials/bench",
    )
    write_collider(stage, "/workbench/top", top, massless=False)
    leg_h = 0.75 - sz
    for i, (x, y) in enumerate([(-1, -1), (-1, 1), (1, -1), (1, 1)]):
        leg = Geom(
            f"leg_{i}",
            tf((BENCH_CENTER_X + x * (sx / 2 - 0.05), y * (sy / 2 - 0.05), -sz - leg_h / 2)),
            box=(0.05, 0.05, leg_h),
            color=(0.3, 0.3, 0.3),
        )
        write_geom(stage, f"/workbench/legs/{leg.name}", leg)
    stage.GetRootLayer().Save()
    written.append(stage.GetRootLayer().realPath)

    library = object_library()
    bodies = []
    for name, material, geoms, rest in library:
        body = _solid_body(name, geoms, MATERIALS[material][0])
        body.custom_data = {f"arm_warp:rest:{key}": value for key, value in rest.items()}
        bodies.append(body)
    written.append(
        _write_bodies(
            os.path.join(out_dir, "objects.usda"),
            "/objects",
            "The 25-object library of the method's section 2.6. Written by scripts/build_assets.py.",
            bodies,
            "/objects",
        )
    )

    pegs = []
    for name, width in PEGS.items():
        if name == "square":
            geom = Geom("collision_0", tf((0, 0, PEG_LENGTH / 2)), box=(width, width, PEG_LENGTH))
        else:
            geom = Geom("collision_0", tf((0, 0, PEG_LENGTH / 2)), cylinder=(width / 2, PEG_LENGTH))
        geom.material, geom.color = "/pegs/materials/metal", MATERIALS["metal"][2]
        pegs.append(_solid_body(f"peg_{name}", [geom], MATERIALS["metal"][0]))
    written.append(
        _write_bodies(
            os.path.join(out_dir, "pegs.usda"),
            "/pegs",
            "Assembly pegs. Written by scripts/build_assets.py.",
            pegs,
            "/pegs",
        )
    )
    for name, body, doc in (
        ("slotted_base", _slotted_base(), "Base with a square and a round slot. Written by scripts/build_assets.py."),
        ("container", _container(), "Open container for the place task. Written by scripts/build_assets.py."),
    ):
        written.append(_write_bodies(os.path.join(out_dir, f"{name}.usda"), f"/{name}", doc, [body]))

    occ = Geom("panel", np.eye(4), box=OCCLUDER_SIZE, color=(0.12, 0.12, 0.13))
    occluder = Body("occluder", np.eye(4), 0.05, np.zeros(3), _box_inertia(0.05, OCCLUDER_SIZE), visuals=[occ])
    written.append(
        _write_bodies(
            os.path.join(out_dir, "occluder.usda"),
            "/occluder",
            "Occluder panel: visible, collides with nothing. Written by scripts/build_assets.py.",
            [occluder],
        )
    )
    return written
