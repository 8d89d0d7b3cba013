"""Wrist RGB-D camera: Newton's ray tracer for the G-buffer, our kernel for light, texture, glare, noise and depth.

The camera of Table 2 of the method: mounted on the wrist, 640×480, field of view 57°×43°, 30 Hz. The learning
view (80×60 by default) is ray-traced directly at its own resolution with the same intrinsics — one ray a pixel,
never 307,200 rays pooled away. The full 640×480 frame is rendered at the camera's rate for the first
``full_frame_views`` worlds only (``frame_rgb``, ``frame_depth``: recordings, or a model that needs it), or on demand
for every world (``render_full``). A full frame takes 44 bytes a pixel (Newton's G-buffer: ray and forward depth,
normal, albedo, shape index, 28 bytes; our depth and colour, 16): 13.5 MB a world, 13.8 GB for 1024 worlds.

Per update, Newton's ``SensorCamera`` returns the G-buffer (ray distance, forward depth, world normal, albedo and
shape index) for every world's view; ``shade_camera_kernel`` then makes the two images a real RGB-D camera gives:

* **Colour** (``rgb``, ``(world_count, 3, H, W)`` in [0, 1]): a directional light of the world's illuminance
  (0–10,000 lux) from its azimuth and elevation, at a fixed exposure: a white Lambertian surface facing the light
  reaches full scale at ``LUX_FULL_SCALE``, so a dark workshop gives a dark image whose fixed read noise
  dominates and a bright one saturates. A share ``AMBIENT`` of the light arrives diffusely from all around. The
  bench and the floor carry the world's background texture (metal, glass, wood, fabric, checker; procedural, in
  world coordinates); metal and glass are glossy (Blinn-Phong), as is a metal target, so glare appears on and near
  reflective parts. Occluders are whatever the scene holds between the camera and the target. Gaussian noise of the
  world's σ is added in display space (after the sRGB curve), then the image is clipped to [0, 1].
* **Depth** (``depth``, ``(world_count, H, W)`` [m], 0 where invalid, as RGB-D cameras report it): z-depth along
  the optical axis with noise growing with range (σ = a + b z², a structured-light/stereo model) and with the light
  (× (1 + lux / ``SUNLIGHT_NOISE_LUX``): ambient light drowns an active sensor's pattern), quantised to 1 mm, invalid
  outside 0.07–3 m, dropping out at grazing angles (incidence beyond 70°, certainly beyond 85°), on most glass
  pixels, on glossy surfaces seen head-on (``SPECULAR_DROPOUT``) and more often in strong light
  (``SUNLIGHT_DROPOUT``).

Randomness is counter-based (seed, frame, world, pixel) with the frame counter on the device, so a captured CUDA
graph draws new noise every replay; the seed is the world's run's and the world its index in that run
(``streams``), so that a run's block of a population draws the noise of the solo env of its seed. The caller
refits the model's BVH (``model.bvh_refit_shapes``) before an update on a moved scene, as for Newton's own camera.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp
from newton.sensors import SensorCamera

from .frames import MountedSensor, SensorRate, masked_out
from .streams import RandomStreams, stream_seed, stream_world

WIDTH, HEIGHT = 640, 480
"""Full frame of the camera [px] (Table 2)."""
FOV_DEG = (57.0, 43.0)
"""Horizontal and vertical field of view [deg] (Table 2)."""
RATE_HZ = 30
"""Frame rate [Hz] (Table 2)."""

LUX_FULL_SCALE = 2000.0
"""Illuminance at which a white Lambertian surface facing the light reaches full scale [lux] (fixed exposure)."""
AMBIENT = 0.3
"""Share of the light that arrives diffusely from everywhere (workshop inter-reflection) [-]."""
MISS_RADIANCE = 0.05
"""Linear radiance of rays that hit nothing (the far workshop), per unit of exposure [-]."""
DEPTH_RANGE = (0.07, 3.0)
"""Valid depth range [m] (a short-range wrist RGB-D camera)."""
DEPTH_NOISE = (0.001, 0.002)
"""Depth noise σ = a + b z² [m, 1/m]."""
DEPTH_UNIT = 0.001
"""Depth quantisation [m]."""
GRAZING_COS = (math.cos(math.radians(70.0)), math.cos(math.radians(85.0)))
"""Depth drops out with a probability rising from 0 to 1 as the incidence cosine falls between these [-]."""
GLASS_DROPOUT = 0.6
"""Share of depth pixels lost on glass [-]."""
SUNLIGHT_NOISE_LUX = 5000.0
"""Illuminance at which the depth noise has doubled [lux]: ambient light drowns an active depth sensor's own
pattern, so its noise grows as σ (1 + lux / this)."""
SUNLIGHT_DROPOUT = (2000.0, 10000.0, 0.3)
"""Depth dropout from strong light: rising linearly from 0 at the first illuminance to the share (third) at the
second [lux, lux, -]."""
SPECULAR_DROPOUT = (math.cos(math.radians(20.0)), 0.5)
"""Depth dropout on glossy surfaces (metal, glass) seen within this incidence cosine of their normal, where the
projector's light comes straight back and saturates the sensor: the share lost there [-, -]."""

SURFACE_DIFFUSE = wp.constant(0)
"""Surface class (``shape_surface``) of a matte shape: its albedo, no gloss."""
SURFACE_BACKGROUND = wp.constant(1)
"""Surface class of the bench and floor: the world's background texture."""
SURFACE_METAL = wp.constant(2)
"""Surface class of a glossy metal shape."""
TEXTURES = ("metal", "glass", "wood", "fabric", "checker")
"""Background texture classes in the order of their ids (as ``arm_warp.sim.randomization.TEXTURES``)."""
TEXTURE_METAL, TEXTURE_GLASS, TEXTURE_WOOD, TEXTURE_FABRIC, TEXTURE_CHECKER = (wp.constant(i) for i in range(5))
_MISS = wp.constant(wp.uint32(0xFFFFFFFF))
_TILED = SensorCamera.RenderConfig(render_order=SensorCamera.RenderOrder.TILED)
"""Newton's tracer renders in tiles of 16×8 pixels of one view (``RenderOrder.TILED``), so that neighbouring threads
trace neighbouring rays through the same world's BVH (its default order, the same pixel of every view side by side,
is several times slower: ``docs/performance.md``)."""

wp.set_module_options({"enable_backward": False})


@wp.kernel
def pinhole_rays_kernel(width: int, height: int, tan_half_fov: wp.vec2, rays: wp.array4d[wp.vec3f]):
    """Camera-space rays of a pinhole camera with separate horizontal and vertical fields of view (looking −Z)."""
    y, x = wp.tid()
    u = (2.0 * (float(x) + 0.5) / float(width) - 1.0) * tan_half_fov[0]
    v = (1.0 - 2.0 * (float(y) + 0.5) / float(height)) * tan_half_fov[1]
    rays[y, x, 0, 0] = wp.vec3f(0.0)
    rays[y, x, 0, 1] = wp.normalize(wp.vec3f(u, v, -1.0))


@wp.func
def _unpack_linear(packed: wp.uint32) -> wp.vec3:
    """Packed sRGB albedo (R in the low byte) to linear reflectance."""
    r = float((packed >> wp.uint32(0)) & wp.uint32(0xFF)) / 255.0
    g = float((packed >> wp.uint32(8)) & wp.uint32(0xFF)) / 255.0
    b = float((packed >> wp.uint32(16)) & wp.uint32(0xFF)) / 255.0
    return wp.vec3(wp.pow(r, 2.2), wp.pow(g, 2.2), wp.pow(b, 2.2))


@wp.func
def _background(texture: int, p: wp.vec3) -> wp.vec4:
    """Linear albedo (xyz) and gloss (w) of a background texture at world point ``p``."""
    if texture == TEXTURE_METAL:  # brushed steel: streaks along x
        s = 0.5 + 0.06 * wp.sin(p[1] * 900.0) + 0.04 * wp.sin(p[1] * 230.0 + 1.3)
        return wp.vec4(s, s, s * 1.02, 0.8)
    if texture == TEXTURE_GLASS:  # dark, mirror-like
        return wp.vec4(0.04, 0.05, 0.06, 1.0)
    if texture == TEXTURE_WOOD:  # grain rings
        g = 0.5 + 0.5 * wp.sin(60.0 * p[0] + 6.0 * wp.sin(9.0 * p[1]))
        return wp.vec4(0.42 + 0.18 * g, 0.24 + 0.12 * g, 0.10 + 0.05 * g, 0.05)
    if texture == TEXTURE_FABRIC:  # fine weave
        w = 0.5 + 0.5 * wp.sin(700.0 * p[0]) * wp.sin(700.0 * p[1])
        return wp.vec4(0.12 + 0.10 * w, 0.14 + 0.10 * w, 0.22 + 0.12 * w, 0.0)
    # checker of 25 mm squares
    c = (int(wp.floor(p[0] / 0.025)) + int(wp.floor(p[1] / 0.025))) % 2
    a = wp.where(c == 0, 0.05, 0.8)
    return wp.vec4(a, a, a, 0.1)


@wp.kernel
def shade_camera_kernel(
    # Model:
    shape_count: int,
    shape_surface: wp.array[wp.int32],
    streams: RandomStreams,
    seed: int,
    write_rgb: int,
    # Data in:
    camera_rays: wp.array4d[wp.vec3f],
    mount_transform: wp.array[wp.transformf],
    world_mask: wp.array[wp.int32],
    update_count: wp.array[wp.int32],
    lux: wp.array[float],
    light_azimuth: wp.array[float],
    light_elevation: wp.array[float],
    texture: wp.array[wp.int32],
    noise_std: wp.array[float],
    ray_depth: wp.array3d[float],
    forward_depth: wp.array3d[float],
    normal: wp.array3d[wp.vec3f],
    albedo: wp.array3d[wp.uint32],
    shape_index: wp.array3d[wp.uint32],
    # Data out:
    depth: wp.array3d[float],
    rgb: wp.array4d[float],
):
    world, y, x = wp.tid()
    if masked_out(world_mask, world):
        return
    height = depth.shape[1]
    width = depth.shape[2]
    hsh = wp.uint32(update_count[0]) * wp.uint32(747796405) + wp.uint32(stream_seed(streams, world) + seed)
    state = wp.rand_init(wp.int32(hsh), (stream_world(streams, world) * height + y) * width + x)

    camera = mount_transform[world]
    d_world = wp.transform_vector(camera, wp.vec3(camera_rays[y, x, 0, 1]))
    origin = wp.transform_get_translation(camera)
    shape = shape_index[world, y, x]
    hit = shape != _MISS and int(shape) < shape_count
    t = ray_depth[world, y, x]
    p = origin + t * d_world
    n = wp.vec3(normal[world, y, x])
    surface = SURFACE_DIFFUSE
    if hit:
        surface = shape_surface[int(shape)]
    tex = texture[world]

    # --- depth ---
    z = forward_depth[world, y, x]
    light = lux[world]
    sigma = (wp.static(DEPTH_NOISE[0]) + wp.static(DEPTH_NOISE[1]) * z * z) * (
        1.0 + light / wp.static(SUNLIGHT_NOISE_LUX)
    )
    z_noisy = wp.round((z + sigma * wp.randn(state)) / wp.static(DEPTH_UNIT)) * wp.static(DEPTH_UNIT)
    # The range limits apply to what the camera measures, noise included.
    valid = hit and z_noisy >= wp.static(DEPTH_RANGE[0]) and z_noisy <= wp.static(DEPTH_RANGE[1])
    incidence = wp.abs(wp.dot(n, d_world))
    p_drop = wp.clamp((wp.static(GRAZING_COS[0]) - incidence) / wp.static(GRAZING_COS[0] - GRAZING_COS[1]), 0.0, 1.0)
    glossy = surface == SURFACE_METAL or (
        surface == SURFACE_BACKGROUND and (tex == TEXTURE_GLASS or tex == TEXTURE_METAL)
    )
    if surface == SURFACE_BACKGROUND and tex == TEXTURE_GLASS:
        p_drop = wp.max(p_drop, wp.static(GLASS_DROPOUT))
    if glossy and incidence > wp.static(SPECULAR_DROPOUT[0]):
        p_drop = wp.max(p_drop, wp.static(SPECULAR_DROPOUT[1]))
    strong = wp.clamp(
        (light - wp.static(SUNLIGHT_DROPOUT[0])) / wp.static(SUNLIGHT_DROPOUT[1] - SUNLIGHT_DROPOUT[0]), 0.0, 1.0
    )
    p_drop = 1.0 - (1.0 - p_drop) * (1.0 - wp.static(SUNLIGHT_DROPOUT[2]) * strong)
    drop = wp.randf(state) < p_drop
    depth[world, y, x] = wp.where(valid and not drop, z_noisy, 0.0)

    if write_rgb == 0:
        return
    # --- colour ---
    exposure = lux[world] / wp.static(LUX_FULL_SCALE)
    az = light_azimuth[world]
    el = light_elevation[world]
    to_light = wp.vec3(wp.cos(el) * wp.cos(az), wp.cos(el) * wp.sin(az), wp.sin(el))
    radiance = wp.vec3(wp.static(MISS_RADIANCE) * exposure)
    if hit:
        base = _unpack_linear(albedo[world, y, x])
        gloss = float(0.0)
        shininess = float(60.0)
        if surface == SURFACE_BACKGROUND:
            b = _background(tex, p)
            base = wp.vec3(b[0], b[1], b[2])
            gloss = b[3]
            shininess = wp.where(tex == TEXTURE_GLASS, 400.0, 60.0)
        elif surface == SURFACE_METAL:
            gloss = 0.7
            shininess = 80.0
        if wp.dot(n, d_world) > 0.0:
            n = -n
        lambert = wp.max(wp.dot(n, to_light), 0.0)
        half = wp.normalize(to_light - d_world)
        spec = gloss * wp.pow(wp.max(wp.dot(n, half), 0.0), shininess) * wp.where(lambert > 0.0, 1.0, 0.0)
        diffuse = exposure * (wp.static(AMBIENT) + wp.static(1.0 - AMBIENT) * lambert)
        radiance = diffuse * base + wp.vec3(exposure * spec * 4.0)
    sigma_rgb = noise_std[world]
    for c in range(3):
        v = wp.pow(wp.clamp(radiance[c], 0.0, 1.0), 1.0 / 2.2)
        rgb[world, c, y, x] = wp.clamp(v + sigma_rgb * wp.randn(state), 0.0, 1.0)


class _View:
    """Rays, G-buffer and outputs of one resolution."""

    def __init__(self, tracer: SensorCamera, world_count: int, width: int, height: int, fov_deg, rgb: bool, device):
        tan_half = wp.vec2(math.tan(math.radians(fov_deg[0]) / 2), math.tan(math.radians(fov_deg[1]) / 2))
        self.rays = wp.empty((height, width, 1, 2), dtype=wp.vec3f, device=device)
        wp.launch(
            pinhole_rays_kernel,
            dim=(height, width),
            inputs=[width, height, tan_half],
            outputs=[self.rays],
            device=device,
        )
        self.ray_depth = tracer.allocate_image_depth(world_count, width, height)
        self.forward_depth = tracer.allocate_image_depth_forward(world_count, width, height)
        self.normal = tracer.allocate_image_normal(world_count, width, height)
        self.albedo = tracer.allocate_image_albedo(world_count, width, height) if rgb else None
        self.shape_index = tracer.allocate_image_shape_index(world_count, width, height)
        self.depth = wp.zeros((world_count, height, width), dtype=float, device=device)
        self.rgb = wp.zeros(
            (world_count, 3, height, width) if rgb else (world_count, 3, 1, 1), dtype=float, device=device
        )


class WristCamera(MountedSensor):
    """The wrist RGB-D camera of every world, batched (see the module docstring).

    Args:
        model: The Newton model of ``world_count`` worlds.
        mount_site: The camera's site shape per world, shape ``(world_count,)``; the camera looks along the site's −Z.
        physics_dt: Physics step [s]; the camera's rate runs on this clock.
        shape_surface: Surface class per shape (``SURFACE_*``), shape ``(shape_count,)``; the caller may rewrite it
            between updates (e.g. when a world's target changes material).
        width: Learning-view width [px].
        height: Learning-view height [px].
        rgb: Shade the colour image as well as the depth.
        rate_hz: Frame rate [Hz].
        fov_deg: Horizontal and vertical field of view [deg].
        seed: Offset of the image and depth noise's seed from each world's stream seed (this sensor's own stream).
        target_body: The task's target body per world, for ``target_pose``; ``None`` leaves it zero.
        tracer: A ``SensorCamera`` of ``model`` to share (with the lidar); one is made if ``None``.
        full_frame_views: Worlds 0 … K−1 whose full 640×480 colour and depth frame is also rendered at every update
            (the env's first K worlds: in a population, those of the first run).
        streams: The worlds' random streams (``streams.RandomStreams``); ``None``: one run of seed 0.
    """

    def __init__(
        self,
        model,
        mount_site: wp.array,
        *,
        physics_dt: float,
        shape_surface: wp.array,
        width: int = 80,
        height: int = 60,
        rgb: bool = True,
        rate_hz: float = RATE_HZ,
        fov_deg: tuple[float, float] = FOV_DEG,
        seed: int = 0,
        target_body: wp.array | None = None,
        tracer: SensorCamera | None = None,
        full_frame_views: int = 0,
        streams: RandomStreams | None = None,
    ):
        if width < 1 or height < 1:
            raise ValueError(f"camera view must be at least 1x1 px, got {width}x{height}")
        if not all(0.0 < f < 180.0 for f in fov_deg):
            raise ValueError(f"field of view must be in (0, 180) degrees, got {fov_deg}")
        super().__init__(model, mount_site, target_body, streams)
        if not 0 <= full_frame_views <= self.world_count:
            raise ValueError(f"full_frame_views must lie in [0, {self.world_count}], got {full_frame_views}")
        if shape_surface.shape != (model.shape_count,):
            raise ValueError("shape_surface must have one entry per shape")
        self.rate = SensorRate(rate_hz, physics_dt)
        self.fov_deg = tuple(fov_deg)
        self.seed = seed
        self.rgb_enabled = rgb
        self.shape_surface = shape_surface
        self.tracer = tracer if tracer is not None else SensorCamera(model, load_textures=False)
        self._view = _View(self.tracer, self.world_count, width, height, fov_deg, rgb, self.device)
        self._full: _View | None = None
        self.depth = self._view.depth
        """Depth of the learning view [m] (0 where invalid), shape ``(world_count, height, width)``."""
        self.rgb = self._view.rgb
        """Colour of the learning view in [0, 1], ``(world_count, 3, height, width)`` (``(…, 3, 1, 1)`` if off)."""
        self.shape_index = self._view.shape_index
        """Shape seen by each learning-view pixel (``0xFFFFFFFF``: nothing), ``(world_count, height, width)``."""
        self._stream = None
        if full_frame_views:
            self._stream = _View(self.tracer, full_frame_views, WIDTH, HEIGHT, fov_deg, True, self.device)
        self.frame_depth = self._stream.depth if self._stream else None
        """Depth of the full frame of worlds 0 … K−1 [m], ``(K, 480, 640)``; ``None`` without ``full_frame_views``."""
        self.frame_rgb = self._stream.rgb if self._stream else None
        """Colour of the full frame of worlds 0 … K−1 in [0, 1], ``(K, 3, 480, 640)``."""

    @property
    def width(self) -> int:
        return self.depth.shape[2]

    @property
    def height(self) -> int:
        return self.depth.shape[1]

    def update(
        self,
        state,
        lux: wp.array,
        light_azimuth: wp.array,
        light_elevation: wp.array,
        texture: wp.array,
        noise_std: wp.array,
        *,
        world_mask: wp.array | None = None,
    ) -> None:
        """Render the learning view of every world (or of the worlds where ``world_mask`` is 1), and the full frame
        of the first ``full_frame_views`` of them.

        Args:
            state: The state to render (its BVH refitted by the caller).
            lux: Illuminance per world [lux].
            light_azimuth: Light azimuth per world [rad].
            light_elevation: Light elevation per world [rad].
            texture: Background texture id per world (``TEXTURE_*``).
            noise_std: Colour noise σ per world [-, on intensities in 0–1].
            world_mask: int32 ``(world_count,)``; worlds at 0 keep their images. ``None``: all worlds.
        """
        conditions = (lux, light_azimuth, light_elevation, texture, noise_std)
        self._locate(state)
        world_indices = self._views(world_mask)
        self._trace(self._view, state, conditions, world_mask, world_indices, self.rgb_enabled)
        if self._stream is not None:
            self._trace(self._stream, state, conditions, world_mask, world_indices, True)
        self._finish(state, world_mask)

    def render_full(
        self,
        state,
        lux,
        light_azimuth,
        light_elevation,
        texture,
        noise_std,
        *,
        width: int = WIDTH,
        height: int = HEIGHT,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Render the full frame (640×480 by default) of every world on demand, outside the step loop.

        Returns:
            Host arrays: colour ``(world_count, height, width, 3)`` in [0, 1] and depth ``(world_count, height,
            width)`` [m].
        """
        if self._full is None or self._full.depth.shape[1:] != (height, width):
            self._full = _View(self.tracer, self.world_count, width, height, self.fov_deg, True, self.device)
        self._locate(state)
        self._trace(self._full, state, (lux, light_azimuth, light_elevation, texture, noise_std), None, None, True)
        self._finish(state, None)
        return self._full.rgb.numpy().transpose(0, 2, 3, 1), self._full.depth.numpy()

    def _trace(self, view: _View, state, conditions, world_mask, world_indices, rgb: bool) -> None:
        """Ray-trace and shade ``view``, whose K views are those of worlds 0 … K−1 (the sensor frames located;
        ``world_indices`` from ``_views``)."""
        model = self.model
        views = view.depth.shape[0]
        self.tracer.update(
            state,
            self.mount_transform[:views],
            view.rays,
            depth_image=view.ray_depth,
            forward_depth_image=view.forward_depth,
            normal_image=view.normal,
            albedo_image=view.albedo if rgb else None,
            shape_index_image=view.shape_index,
            world_indices=world_indices[:views] if world_indices is not None else None,
            render_config=_TILED,
        )
        albedo = view.albedo if rgb else view.shape_index  # unread when rgb is off
        wp.launch(
            shade_camera_kernel,
            dim=view.depth.shape,
            inputs=[
                model.shape_count,
                self.shape_surface,
                self.streams,
                self.seed,
                int(rgb),
                view.rays,
                self.mount_transform,
                self._mask(world_mask),
                self.update_count,
                *conditions,
                view.ray_depth,
                view.forward_depth,
                view.normal,
                albedo,
                view.shape_index,
            ],
            outputs=[view.depth, view.rgb],
            device=self.device,
        )


def save_frames_png(path: str, rgb: np.ndarray, depth: np.ndarray, *, max_depth: float = 1.0) -> None:
    """Write colour and depth images of a few worlds side by side as one PNG: a row per world.

    Args:
        path: Output file.
        rgb: ``(worlds, H, W, 3)`` in [0, 1] (as ``render_full`` returns), or ``(worlds, 3, H, W)``.
        depth: ``(worlds, H, W)`` [m], 0 invalid (drawn black); near is bright, ``max_depth`` and beyond dark.
        max_depth: Depth drawn darkest [m].
    """
    from PIL import Image

    if rgb.shape[1] == 3 and rgb.shape[-1] != 3:
        rgb = rgb.transpose(0, 2, 3, 1)
    shade = np.where(depth > 0, 1.0 - 0.85 * np.clip(depth / max_depth, 0.0, 1.0), 0.0)
    rows = [np.concatenate([rgb[w], np.repeat(shade[w][..., None], 3, axis=2)], axis=1) for w in range(len(rgb))]
    Image.fromarray((np.concatenate(rows, axis=0) * 255).round().astype(np.uint8)).save(path)
