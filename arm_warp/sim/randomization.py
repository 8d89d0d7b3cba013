"""Per-world disturbances of the method's Table 3 and the physical randomisation, drawn on reset by a Warp kernel.

Every draw comes from Warp's counter-based RNG seeded with ``(seed, world, episode)`` — the seed of the world's run
and the world's index in that run (``arm_warp.sensors.streams``) — so a world's draws depend only on the seed, its
index and how many episodes that world has started: the same seed gives the same trajectories, whatever the other
worlds do, and a run's block of a population draws what the solo env of its seed draws.

Table 3 (distributions as stated there; a normal is clipped to the stated range):

==========================  ===================================  ==========================================
parameter                   range                                draw
==========================  ===================================  ==========================================
light intensity             0–10,000 lux                         uniform
light direction             azimuth 0–360°, elevation 0–90°      uniform
occlusion ratio             0–70 % of the target's image area    uniform
occluder speed              0–0.3 m/s                            normal (μ 0.1, σ 0.05), clipped
background texture          metal, glass, wood, fabric, checker  uniform over the five classes
visual noise σ              0.01–0.05                            uniform
force drift                 0–0.5 N                              normal (μ 0.2, σ 0.1), clipped; the drift
                                                                 direction is uniform on the sphere
==========================  ===================================  ==========================================

Physical: the object (a uniform choice among the task's variants), its material (metal, plastic, wood: sets the
density, hence the mass, and the friction, each jittered by ±10 %), its position on the bench and yaw, and the
pose of the container or slotted base.

Held disturbance (``level`` ≥ 0, for robustness curves): the draws that have an intensity are held at the share
``level`` ∈ [0, 1] of their Table 3 range instead of drawn — occlusion ratio 0.7·level, occluder speed
0.3·level m/s, visual noise σ 0.01 + 0.04·level, force drift 0.5·level N (direction still uniform). Light
intensity and direction and the background texture have no order of severity and are drawn as in Table 3.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..sensors import camera as camera_sensor
from ..sensors.camera import TEXTURES  # the background texture classes, in the order of their ids
from ..sensors.streams import RandomStreams, stream_seed, stream_world
from .prop_spec import MATERIALS

__all__ = ["TEXTURES", "Disturbances", "Randomization", "allocate", "sample_disturbances_kernel", "to_numpy"]

MATERIAL_NAMES = tuple(MATERIALS)
"""The object materials, in the order of their ids."""
MATERIAL_DENSITY = tuple(density for density, _, _ in MATERIALS.values())
"""Density of each material [kg/m³]."""
MATERIAL_FRICTION = tuple(friction for _, friction, _ in MATERIALS.values())
"""Friction of each material against the bench [-]."""

LUX_RANGE = (0.0, 10000.0)
OCCLUSION_RANGE = (0.0, 0.7)
OCCLUDER_SPEED = (0.1, 0.05, 0.0, 0.3)
"""Mean, standard deviation, lower and upper clip [m/s]."""
NOISE_RANGE = (0.01, 0.05)
DRIFT = (0.2, 0.1, 0.0, 0.5)
"""Mean, standard deviation, lower and upper clip [N]."""
OBJECT_X = (0.40, 0.60)
"""Object spawn range along x, in front of the robot [m]."""
OBJECT_Y = (-0.20, 0.20)
PROP_X = (0.40, 0.55)
"""Container / slotted base spawn range along x [m]; y is on the side opposite the object."""
PROP_Y = (0.18, 0.30)


@wp.struct
class Disturbances:
    """Per-world draws, each array shape ``(world_count,)`` unless stated."""

    lux: wp.array[float]
    """Ambient light intensity [lux]."""
    light_azimuth: wp.array[float]
    """[rad]"""
    light_elevation: wp.array[float]
    """[rad]"""
    occlusion_ratio: wp.array[float]
    """Target share of the object's image area to hide [-]."""
    occluder_speed: wp.array[float]
    """[m/s]"""
    texture: wp.array[wp.int32]
    """Background texture class, an index into ``TEXTURES``."""
    visual_noise: wp.array[float]
    """Standard deviation of the image noise [-, on intensities in 0–1]."""
    force_drift: wp.array[wp.vec3]
    """Force drift of the F/T sensor [N], in the sensor frame."""
    variant: wp.array[wp.int32]
    """The object (or peg) of the episode, a variant id."""
    material: wp.array[wp.int32]
    """Index into ``MATERIAL_NAMES``."""
    mass_scale: wp.array[float]
    """Object mass divided by its authored mass [-]."""
    friction: wp.array[float]
    """Object friction [-]."""
    object_pose: wp.array[wp.vec3]
    """Object x, y [m] on the bench and yaw [rad]."""
    prop_pose: wp.array[wp.vec3]
    """Container / base x, y [m] and yaw [rad]."""


def allocate(world_count: int, device) -> Disturbances:
    d = Disturbances()
    for name, dtype in (
        ("lux", float),
        ("light_azimuth", float),
        ("light_elevation", float),
        ("occlusion_ratio", float),
        ("occluder_speed", float),
        ("texture", wp.int32),
        ("visual_noise", float),
        ("force_drift", wp.vec3),
        ("variant", wp.int32),
        ("material", wp.int32),
        ("mass_scale", float),
        ("friction", float),
        ("object_pose", wp.vec3),
        ("prop_pose", wp.vec3),
    ):
        setattr(d, name, wp.zeros(world_count, dtype=dtype, device=device))
    return d


@wp.func
def _clipped_normal(state: wp.uint32, mean: float, std: float, lo: float, hi: float) -> float:
    return wp.clamp(mean + std * wp.randn(state), lo, hi)


@wp.kernel
def sample_disturbances_kernel(
    # Model:
    streams: RandomStreams,
    variant_count: int,
    variant_authored_material: wp.array[wp.int32],
    material_density: wp.array[float],
    material_friction: wp.array[float],
    level: wp.array[float],
    # Data in:
    reset_mask: wp.array[wp.int32],
    episode: wp.array[wp.int32],
    # Data out:
    d: Disturbances,
):
    world = wp.tid()
    if reset_mask[world] == 0:
        return
    state = wp.rand_init(stream_seed(streams, world), stream_world(streams, world) * 7919 + episode[world] * 104729)
    d.lux[world] = wp.randf(state, wp.static(LUX_RANGE[0]), wp.static(LUX_RANGE[1]))
    d.light_azimuth[world] = wp.randf(state, 0.0, 2.0 * wp.pi)
    d.light_elevation[world] = wp.randf(state, 0.0, 0.5 * wp.pi)
    d.occlusion_ratio[world] = wp.randf(state, wp.static(OCCLUSION_RANGE[0]), wp.static(OCCLUSION_RANGE[1]))
    d.occluder_speed[world] = _clipped_normal(
        state,
        wp.static(OCCLUDER_SPEED[0]),
        wp.static(OCCLUDER_SPEED[1]),
        wp.static(OCCLUDER_SPEED[2]),
        wp.static(OCCLUDER_SPEED[3]),
    )
    textures = wp.static(len(TEXTURES))
    d.texture[world] = wp.min(wp.int32(wp.randf(state) * float(textures)), textures - 1)
    d.visual_noise[world] = wp.randf(state, wp.static(NOISE_RANGE[0]), wp.static(NOISE_RANGE[1]))
    direction = wp.normalize(wp.vec3(wp.randn(state), wp.randn(state), wp.randn(state)) + wp.vec3(1.0e-9))
    drift = _clipped_normal(state, wp.static(DRIFT[0]), wp.static(DRIFT[1]), wp.static(DRIFT[2]), wp.static(DRIFT[3]))
    held = level[0]
    if held >= 0.0:  # the same draws are consumed either way, so a world's other draws do not change with it
        d.occlusion_ratio[world] = held * wp.static(OCCLUSION_RANGE[1])
        d.occluder_speed[world] = held * wp.static(OCCLUDER_SPEED[3])
        d.visual_noise[world] = wp.static(NOISE_RANGE[0]) + held * wp.static(NOISE_RANGE[1] - NOISE_RANGE[0])
        drift = held * wp.static(DRIFT[3])
    d.force_drift[world] = drift * direction
    variant = wp.min(wp.int32(wp.randf(state) * float(variant_count)), variant_count - 1)
    d.variant[world] = variant
    material = wp.min(wp.int32(wp.randf(state) * 3.0), 2)
    d.material[world] = material
    authored = variant_authored_material[variant]
    d.mass_scale[world] = material_density[material] / material_density[authored] * wp.randf(state, 0.9, 1.1)
    d.friction[world] = material_friction[material] * wp.randf(state, 0.9, 1.1)
    d.object_pose[world] = wp.vec3(
        wp.randf(state, wp.static(OBJECT_X[0]), wp.static(OBJECT_X[1])),
        wp.randf(state, wp.static(OBJECT_Y[0]), wp.static(OBJECT_Y[1])),
        wp.randf(state, -wp.pi, wp.pi),
    )
    # The prop goes to the side of the bench that the object is not on.
    side = wp.where(d.object_pose[world][1] > 0.0, -1.0, 1.0)
    d.prop_pose[world] = wp.vec3(
        wp.randf(state, wp.static(PROP_X[0]), wp.static(PROP_X[1])),
        side * wp.randf(state, wp.static(PROP_Y[0]), wp.static(PROP_Y[1])),
        wp.randf(state, -0.5, 0.5),
    )


@wp.kernel
def select_variants_kernel(
    # Model:
    target_body: wp.array[wp.int32],
    # Data in:
    done: wp.array[wp.int32],
    variant: wp.array[wp.int32],
    # Data out:
    variant_select: wp.array[wp.int32],
    variant_body: wp.array[wp.int32],
):
    world = wp.tid()
    variant_body[world] = target_body[world]
    variant_select[world] = wp.where(done[world] == 1, variant[world], -1)


@wp.kernel
def randomize_physics_kernel(
    # Model:
    target_body: wp.array[wp.int32],
    target_shapes: wp.array2d[wp.int32],
    # Data in:
    done: wp.array[wp.int32],
    mass_scale: wp.array[float],
    friction: wp.array[float],
    material: wp.array[wp.int32],
    # Data out:
    body_mass: wp.array[float],
    body_inv_mass: wp.array[float],
    body_inertia: wp.array[wp.mat33],
    body_inv_inertia: wp.array[wp.mat33],
    shape_material_mu: wp.array[float],
    shape_surface: wp.array[wp.int32],
):
    """Scale the freshly selected variant's mass and inertia by the episode's material, set its friction, and make
    it glossy for the camera when it is metal."""
    world = wp.tid()
    if done[world] == 0:
        return
    b = target_body[world]
    s = mass_scale[world]
    body_mass[b] = body_mass[b] * s
    body_inv_mass[b] = body_inv_mass[b] / s
    body_inertia[b] = body_inertia[b] * s
    body_inv_inertia[b] = body_inv_inertia[b] * (1.0 / s)
    for r in range(target_shapes.shape[1]):
        shape = target_shapes[world, r]
        if shape >= 0:
            shape_material_mu[shape] = friction[world]
            shape_surface[shape] = wp.where(
                material[world] == 0, camera_sensor.SURFACE_METAL, camera_sensor.SURFACE_DIFFUSE
            )


class Randomization:
    """The draws of every world's episodes and their effect on the model.

    Args:
        scene: The worlds (the target's variants and their authored materials).
        streams: The worlds' random streams (``arm_warp.sensors.streams``): every draw's seed and world index.
    """

    def __init__(self, scene, *, streams: RandomStreams):
        self.scene = scene
        self.model = scene.model
        self.streams = streams
        n, dev = scene.world_count, scene.model.device
        self.disturbances = allocate(n, dev)
        """The current episode's draws of every world."""
        self.level = wp.full(1, -1.0, dtype=float, device=dev)
        """Held disturbance level in [0, 1] for the episodes that start from now on, or -1 for the draws of Table 3 (an
        array, so that captured graphs read the current value; ``hold``)."""
        self._variant_material = wp.array(scene.variant_material, dtype=wp.int32, device=dev)
        self._material_density = wp.array(MATERIAL_DENSITY, dtype=float, device=dev)
        self._material_friction = wp.array(MATERIAL_FRICTION, dtype=float, device=dev)
        self._variant_select = wp.zeros(n, dtype=wp.int32, device=dev)
        self._variant_body = wp.zeros(n, dtype=wp.int32, device=dev)

    def hold(self, level: float | None) -> None:
        """Hold the disturbances of the episodes that start from now on at ``level`` ∈ [0, 1] of their range, or
        draw them from Table 3 again (``None``)."""
        if level is not None and not 0.0 <= level <= 1.0:
            raise ValueError(f"the disturbance level must lie in [0, 1], got {level}")
        self.level.fill_(-1.0 if level is None else float(level))

    def draw(self, done: wp.array, episode: wp.array) -> None:
        """New draws for the worlds where ``done`` is 1, from ``(seed, world, episode)`` of each world's stream."""
        wp.launch(
            sample_disturbances_kernel,
            dim=self.scene.world_count,
            inputs=[
                self.streams,
                len(self.scene.variant_names),
                self._variant_material,
                self._material_density,
                self._material_friction,
                self.level,
                done,
                episode,
            ],
            outputs=[self.disturbances],
            device=self.model.device,
        )

    def apply(self, done: wp.array, solver, shape_surface: wp.array) -> None:
        """Give the worlds where ``done`` is 1 their drawn object variant, mass, friction and camera surface, and tell
        ``solver``."""
        sc, model, d = self.scene, self.model, self.disturbances
        wp.launch(
            select_variants_kernel,
            dim=sc.world_count,
            inputs=[sc.target_body, done, d.variant],
            outputs=[self._variant_select, self._variant_body],
            device=model.device,
        )
        flags = model.select_body_variants(self._variant_select, bodies=self._variant_body)
        wp.launch(
            randomize_physics_kernel,
            dim=sc.world_count,
            inputs=[sc.target_body, sc.target_shapes, done, d.mass_scale, d.friction, d.material],
            outputs=[
                model.body_mass,
                model.body_inv_mass,
                model.body_inertia,
                model.body_inv_inertia,
                model.shape_material_mu,
                shape_surface,
            ],
            device=model.device,
        )
        solver.notify_model_changed(flags)


def to_numpy(d: Disturbances) -> dict[str, np.ndarray]:
    """Host copies of every field, for tests and logs (not for the step loop)."""
    return {name: getattr(d, name).numpy() for name in Disturbances.vars}
