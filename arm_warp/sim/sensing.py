"""Sensing: the three sensors of Table 2 mounted on every world's robot, run at their own rates on the physics clock.

``Sensing`` builds the wrist camera, wrist F/T sensor and end-effector lidar (``arm_warp.sensors``) on the scene's
sites and the signal statistics of eq. 6, hands them the episode's disturbances (light, texture, visual noise, force
drift) and says which of them are due after each physics substep (``pattern``). Its arrays are the sensor
observation groups: ``depth``, ``rgb``, ``wrench``, ``lidar``, ``quality`` and ``target_camera`` (the target's true
pose in the camera frame at the last frame, for the pose losses).
"""

from __future__ import annotations

import numpy as np
import warp as wp
from newton.sensors import SensorCamera

from ..sensors import camera as camera_sensor
from ..sensors import force_torque, lidar, quality
from ..sensors.streams import RandomStreams
from .config import SensorConfig
from .scene import BACKGROUND_SHAPES, Scene


def surface_classes(model) -> wp.array:
    """The camera's surface class of every shape (``arm_warp.sensors.camera.SURFACE_*``): background on the bench top
    and floor, diffuse elsewhere (a reset makes a metal target glossy)."""
    surface = np.full(model.shape_count, camera_sensor.SURFACE_DIFFUSE, dtype=np.int32)
    background = [i for i, label in enumerate(model.shape_label) if label in BACKGROUND_SHAPES]
    surface[background] = camera_sensor.SURFACE_BACKGROUND
    return wp.array(surface, dtype=wp.int32, device=model.device)


class Sensing:
    """The sensors of every world and their statistics.

    Args:
        scene: The worlds (the sensors' sites, the target, the gripper base).
        config: The sensors' settings.
        physics_dt: Physics step [s]: the sensors' clock.
        streams: The worlds' random streams; each sensor draws from its own offset of a world's seed.
        confidence: ``(world_count, 3)`` array whose columns 1 (c_force) and 2 (c_lidar) the statistics write.
        shape_surface: The camera's surface class of every shape (``surface_classes``).
        disturbances: The episodes' draws (``randomization.Disturbances``): light, texture, noise, force drift.
        body_parent_f: The solver's joint-reaction observable, which the F/T sensor reads.
    """

    def __init__(
        self,
        scene: Scene,
        config: SensorConfig,
        *,
        physics_dt: float,
        streams: RandomStreams,
        confidence: wp.array,
        shape_surface: wp.array,
        disturbances,
        body_parent_f: wp.array,
    ):
        model, n, sites = scene.model, scene.world_count, scene.site_shape
        self.world_count = n
        tracer = SensorCamera(model, load_textures=False)
        self.camera = camera_sensor.WristCamera(
            model,
            sites["wrist_camera"],
            physics_dt=physics_dt,
            shape_surface=shape_surface,
            width=config.camera_width,
            height=config.camera_height,
            rgb=config.camera_rgb,
            rate_hz=config.camera_rate_hz,
            seed=11,
            streams=streams,
            target_body=scene.target_body,
            tracer=tracer,
            full_frame_views=config.full_frame_worlds,
        )
        self.force_torque = force_torque.WristForceTorque(
            model,
            scene.gripper_body,
            sites["ft_sensor"],
            physics_dt=physics_dt,
            rate_hz=config.ft_rate_hz,
            window=config.ft_window,
            seed=12,
            streams=streams,
            target_body=scene.target_body,
        )
        self.lidar = lidar.EndEffectorLidar(
            model,
            sites["ee_lidar"],
            physics_dt=physics_dt,
            horizontal_fov_deg=config.lidar_horizontal_fov_deg,
            vertical_fov_deg=config.lidar_vertical_fov_deg,
            rate_hz=config.lidar_rate_hz,
            seed=13,
            streams=streams,
            target_body=scene.target_body,
            tracer=tracer,
        )
        self.quality = quality.SignalQuality(n, confidence, device=model.device)
        self.model = model
        self.disturbances = disturbances
        self.body_parent_f = body_parent_f
        self.groups: dict[str, wp.array] = {
            "depth": self.camera.depth.reshape((n, 1, config.camera_height, config.camera_width))
        }
        """The sensor observation groups by name, each ``(world_count, …)``."""
        if config.camera_rgb:
            self.groups["rgb"] = self.camera.rgb
        self.groups["wrench"] = self.force_torque.window
        self.groups["lidar"] = self.lidar.scan
        self.groups["quality"] = self.quality.stats
        self.groups["target_camera"] = self.camera.target_pose
        self._rates = (self.force_torque.rate, self.camera.rate, self.lidar.rate)

    def pattern(self, physics_step: int, substeps: int) -> tuple[tuple[bool, bool, bool], ...]:
        """Which sensors update after each of the ``substeps`` physics steps that follow ``physics_step``:
        ((F/T, camera, lidar), …)."""
        steps = range(physics_step + 1, physics_step + substeps + 1)
        return tuple(tuple(r.due(k) for r in self._rates) for k in steps)

    def sense(self, state, due: tuple[bool, bool, bool], *, world_mask: wp.array | None = None) -> None:
        """Run the sensors that are ``due`` (F/T, camera, lidar) on ``state``, in every world or where ``world_mask``
        is 1 (the F/T sensor always reads every world, and keeps the tool's motion of every state it does not read)."""
        ft_due, camera_due, lidar_due = due
        d = self.disturbances
        if ft_due:
            self.force_torque.update(state, self.body_parent_f, d.force_drift)
        else:
            self.force_torque.track(state)
        if camera_due or lidar_due:
            self.model.bvh_refit_shapes(state)
        if camera_due:
            self.camera.update(
                state, d.lux, d.light_azimuth, d.light_elevation, d.texture, d.visual_noise, world_mask=world_mask
            )
            image = self.groups["rgb"] if self.camera.rgb_enabled else self.groups["depth"]
            self.quality.update_vision(image, world_mask=world_mask)
        if lidar_due:
            self.lidar.update(state, world_mask=world_mask)
            self.quality.update_lidar(
                self.lidar.ranges,
                self.lidar.valid,
                self.lidar.beam_directions,
                self.lidar.beams_per_row,
                world_mask=world_mask,
            )

    def finish_step(self) -> None:
        """The force statistics of the step's F/T window (after its substeps)."""
        ft = self.force_torque
        self.quality.update_force(ft.window, ft.load_window, ft.reading_count)

    def restart(self, state, done: wp.array) -> None:
        """Fresh readings for the worlds where ``done`` is 1 (their new episode): an empty F/T window and a new camera
        frame and lidar scan, not the last readings of the episode before (those went to the final observations)."""
        self.force_torque.clear(done)
        self.sense(state, (False, True, True), world_mask=done)
        self.finish_step()

    def count_restart(self) -> None:
        """What ``restart`` changes in a step that resets no world: the camera's and lidar's noise counters, which
        run on the physics clock whichever worlds an update covers."""
        self.camera.count_update()
        self.lidar.count_update()
