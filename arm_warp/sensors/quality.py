"""Signal statistics for the SNR-aware fusion (eq. 6 of the method) and the rule-based confidences of §2.2.

Per world and modality (vision, force, lidar) the inputs of g_SNR: mean μ, variance σ², entropy H, and the
sensor-specific measure of §2.3, written to ``stats`` ``(world_count, 3, 4)`` as ``[μ, σ², H, q]``:

* **vision** (the learning view's luminance, in [0, 1]): μ and σ² over the pixels; H the Shannon entropy [bit] of a
  16-bin histogram; q the *clarity*: the share of the image's high-frequency (Laplacian) energy that lies at the
  scale of structure rather than at the single-pixel scale where sensor noise lives,
  ``q = E[(∇²(B*I))²] / (E[(∇²(B*I))²] + E[(∇²(I − B*I))²] + ε)`` with B a 3×3 box blur, over the interior pixels.
  Edges and texture raise it; noise (white, so mostly at the finest scale) and flat occluders covering the
  scene lower it — which a plain Laplacian variance would not do for noise.
* **force** (the F/T window, force channels): μ the magnitude of the window's mean force [N]; σ² the summed
  variance of the three channels [N²]; H the differential entropy of a Gaussian of that per-channel variance
  [nat]; q the *stability*: the share of the detrended power spectral density (a DFT over the window) in the
  lowest eighth of the band (below 12.5 Hz at 100 Hz), 1 for a perfectly steady signal.
* **lidar** (valid returns): μ and σ² of the ranges [m, m²]; H the Gaussian entropy of the ranges [nat]; q the
  *density uniformity* ``1 / (1 + CV²)`` of the spacing between neighbouring valid points of a scan line (CV the
  coefficient of variation, i.e. the point-density variance normalised by its mean), 0 with fewer than two
  spacings.

Confidences (§2.2), written into columns 1 and 2 of the caller's ``(world_count, 3)`` array (column 0, c_vision, is
learned, eq. 4). Each reads its sensor's degradation, not the arm's motion or the scene:

* **c_force** — "signal variance estimation", read as the variance of what the arm's motion does not explain. The
  input is the compensated force ``e_t = F_t − L_t``: each reading minus the tool load ``L_t`` (the tool's own weight
  and inertia from the joint state, ``force_torque``), over the readings of the episode in the window. The sensor's
  two degradations, its white noise and its drift (Table 3's force shift, drawn per episode), are stationary over an
  episode, and both are tared in the episode's first full window, where every task starts with the gripper open in
  free space and ``e_t`` is the drift plus noise, then held: later, the fingers squeezing an object, contacts made or
  broken and a held object moving in the grip change ``e_t`` through the scene, not through the sensor. Two factors:

  - *noise*: the per-channel white-noise variance ``σ̂² = median_t ‖Δ²e_t − k Δ²L_t‖² / (6 · CHI2_3_MEDIAN)``
    (``force_noise``) from the second differences ``Δ²x_t = x_{t+1} − 2x_t + x_{t−1}`` of the m readings (white
    noise of σ per channel makes ``‖Δ²n‖²`` 6σ² times a χ² of 3 degrees of freedom; a load that moves smoothly with
    the arm barely reaches them), after the least-squares share ``k Δ²L`` that an error in the tool's mass explains;
    ``c_noise = 1 / (1 + σ̂² / FORCE_NOISE_REF²)``. The median, not the mean: white noise reaches every reading,
    while a contact's step or impulse in the tare window reaches only the two or three second differences around it.
  - *drift*: the bias ``b̂`` (``force_bias``), the mean of ``e_t`` over the same window.
    ``c_drift = 1 / (1 + ‖b̂‖² / FORCE_BIAS_REF²)``.

  ``c_force = c_noise · c_drift``; 1 before the episode's first reading. The clean sensor (0.05 N noise, 0.1 N steps)
  scores about 0.9 at rest and under random torques of half the UR5e's limits (0.8 at the full limits, where the
  accelerations differenced over a physics step leave a few tenths of a newton of the inertia unexplained); white
  noise of 0.5 N, or the largest drift of Table 3 (0.5 N), 0.15 or less.
* **c_lidar** — "the proportion of effective point clouds": the share of the beams that return a point (valid) times
  the share of the scan's local triples — three neighbouring valid beams of a scan line — whose middle range lies
  within ``LIDAR_CONSISTENCY`` standard deviations of the line through its neighbours, ``|Δ²r| ≤ 3 √6 σ(r)`` with σ(r)
  the lidar's nominal noise (1 with no triple). Dropout and out-of-range returns lower the first factor, range noise
  beyond the nominal the second; a smooth surface at 1° spacing bends the ranges by well under σ, so the arm's motion
  does not, and a surface edge costs the two triples that straddle it.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from .frames import masked_out
from .lidar import RANGE_NOISE

wp.set_module_options({"enable_backward": False})

VISION, FORCE, LIDAR = 0, 1, 2
"""Row of each modality in ``stats``."""
STAT_COUNT = 4
"""μ, σ², H, q."""
HISTOGRAM_BINS = wp.constant(16)
FORCE_NOISE_REF = 0.2
"""Per-channel force noise σ at which c_noise is 1/2 [N]: four times the F/T sensor's nominal 0.05 N."""
CHI2_3_MEDIAN = 2.365973884
"""Median of the χ² distribution with 3 degrees of freedom: ‖Δ²n‖² of white noise of σ per channel is 6σ² χ²₃."""
FORCE_BIAS_REF = 0.2
"""Force bias at which c_drift is 1/2 [N]: the mean drift of Table 3."""
LIDAR_CONSISTENCY = 3.0
"""Standard deviations of a triple's second difference within which its middle range agrees with its neighbours."""
CLARITY_FLOOR = 1.0e-8
"""Laplacian energy per pixel below which an image counts as flat [-]."""
BLOCK_DIM = 64
"""Threads per world in the image reductions."""
_GAUSS_ENTROPY = 0.5 * math.log(2.0 * math.pi * math.e)


def _structure_laplacian() -> np.ndarray:
    """The 5×5 kernel ∇²(B * ·): a 4-neighbour Laplacian of a 3×3 box blur."""
    box = np.full((3, 3), 1.0 / 9.0)
    lap = np.array([[0.0, 1.0, 0.0], [1.0, -4.0, 1.0], [0.0, 1.0, 0.0]])
    out = np.zeros((5, 5))
    for i in range(3):
        for j in range(3):
            out[i : i + 3, j : j + 3] += box[i, j] * lap
    return out


@wp.func
def _luminance(image: wp.array4d[float], world: int, y: int, x: int) -> float:
    if image.shape[1] == 3:
        return 0.299 * image[world, 0, y, x] + 0.587 * image[world, 1, y, x] + 0.114 * image[world, 2, y, x]
    return image[world, 0, y, x]


@wp.kernel
def vision_sums_kernel(
    # Model:
    structure_kernel: wp.array2d[float],
    # Data in:
    image: wp.array4d[float],
    world_mask: wp.array[wp.int32],
    # Data out:
    sums: wp.array2d[float],
    histogram: wp.array2d[float],
):
    """Per world: Σ I, Σ I², Σ (∇²BI)², Σ (∇²I − ∇²BI)², and the histogram; one block of threads per world."""
    world, lane = wp.tid()
    if masked_out(world_mask, world):
        return
    height = image.shape[2]
    width = image.shape[3]
    s = float(0.0)
    s2 = float(0.0)
    e_structure = float(0.0)
    e_fine = float(0.0)
    p = lane
    while p < height * width:
        y = p // width
        x = p % width
        v = _luminance(image, world, y, x)
        s += v
        s2 += v * v
        b = wp.clamp(int(v * float(HISTOGRAM_BINS)), 0, HISTOGRAM_BINS - 1)
        wp.atomic_add(histogram, world, b, 1.0)
        if y >= 2 and y < height - 2 and x >= 2 and x < width - 2:
            lap = (
                _luminance(image, world, y - 1, x)
                + _luminance(image, world, y + 1, x)
                + _luminance(image, world, y, x - 1)
                + _luminance(image, world, y, x + 1)
                - 4.0 * v
            )
            structure = float(0.0)
            for i in range(5):
                for j in range(5):
                    structure += structure_kernel[i, j] * _luminance(image, world, y + i - 2, x + j - 2)
            e_structure += structure * structure
            e_fine += (lap - structure) * (lap - structure)
        p += wp.block_dim()
    t0 = wp.tile_sum(wp.tile(s))
    t1 = wp.tile_sum(wp.tile(s2))
    t2 = wp.tile_sum(wp.tile(e_structure))
    t3 = wp.tile_sum(wp.tile(e_fine))
    if lane == 0:
        sums[world, 0] = wp.tile_extract(t0, 0)
        sums[world, 1] = wp.tile_extract(t1, 0)
        sums[world, 2] = wp.tile_extract(t2, 0)
        sums[world, 3] = wp.tile_extract(t3, 0)


@wp.kernel
def vision_stats_kernel(
    pixel_count: int,
    sums: wp.array2d[float],
    histogram: wp.array2d[float],
    world_mask: wp.array[wp.int32],
    stats: wp.array3d[float],
):
    world = wp.tid()
    if masked_out(world_mask, world):
        return
    n = float(pixel_count)
    mean = sums[world, 0] / n
    entropy = float(0.0)
    for b in range(HISTOGRAM_BINS):
        pb = histogram[world, b] / n
        if pb > 0.0:
            entropy -= pb * wp.log2(pb)
        histogram[world, b] = 0.0
    stats[world, 0, 0] = mean
    stats[world, 0, 1] = wp.max(sums[world, 1] / n - mean * mean, 0.0)
    stats[world, 0, 2] = entropy
    # The floor keeps round-off on a flat image from reading as structure or noise.
    stats[world, 0, 3] = sums[world, 2] / (sums[world, 2] + sums[world, 3] + wp.static(CLARITY_FLOOR) * n)


@wp.func
def _force_row(window: wp.array3d[float], world: int, t: int) -> wp.vec3:
    return wp.vec3(window[world, t, 0], window[world, t, 1], window[world, t, 2])


@wp.func
def _second_difference(window: wp.array3d[float], world: int, t: int) -> wp.vec3:
    """Δ²x at reading t of a force window: x_{t+1} − 2x_t + x_{t−1}."""
    return _force_row(window, world, t + 1) - 2.0 * _force_row(window, world, t) + _force_row(window, world, t - 1)


@wp.func
def _unexplained_sq(window: wp.array3d[float], load_window: wp.array3d[float], world: int, t: int, k: float) -> float:
    """‖Δ²(F − L) − k Δ²L‖² = ‖Δ²F − (1 + k) Δ²L‖² at reading t: what neither the tool's own load nor an error in its
    mass (the share k) explains."""
    r = _second_difference(window, world, t) - (1.0 + k) * _second_difference(load_window, world, t)
    return wp.dot(r, r)


@wp.kernel
def force_stats_kernel(
    # Model:
    noise_ref: float,
    bias_ref: float,
    # Data in:
    window: wp.array3d[float],
    load_window: wp.array3d[float],
    reading_count: wp.array[wp.int32],
    # Data out:
    stats: wp.array3d[float],
    force_bias: wp.array[wp.vec3],
    force_noise: wp.array[float],
    confidence: wp.array2d[float],
):
    world = wp.tid()
    taps = window.shape[1]
    mean = wp.vec3(0.0)
    for t in range(taps):
        mean += _force_row(window, world, t)
    mean = mean / float(taps)
    variance = float(0.0)
    for t in range(taps):
        d = _force_row(window, world, t) - mean
        variance += wp.dot(d, d)
    variance = variance / float(taps)
    # Power spectral density of the detrended force channels at the DFT bins 1 .. taps/2.
    low_bins = wp.max(taps // 8, 1)
    power_low = float(0.0)
    power = float(0.0)
    for k in range(1, taps // 2 + 1):
        pk = float(0.0)
        for c in range(3):
            re = float(0.0)
            im = float(0.0)
            for t in range(taps):
                phase = 2.0 * wp.pi * float(k * t) / float(taps)
                x = window[world, t, c] - mean[c]
                re += x * wp.cos(phase)
                im -= x * wp.sin(phase)
            pk += re * re + im * im
        power += pk
        if k <= low_bins:
            power_low += pk
    stats[world, 1, 0] = wp.length(mean)
    stats[world, 1, 1] = variance
    stats[world, 1, 2] = wp.static(_GAUSS_ENTROPY) + 0.5 * wp.log(variance / 3.0 + 1.0e-12)
    stats[world, 1, 3] = wp.where(power > 1.0e-12, power_low / wp.max(power, 1.0e-12), 1.0)

    # The confidence reads the compensated force e = F − L over the episode's readings (the newest m of the window).
    count = reading_count[world]
    m = wp.min(count, taps)
    first = taps - m
    if count <= taps:  # the tare: the first full window of the episode
        bias = wp.vec3(0.0)
        for t in range(first, taps):
            bias += _force_row(window, world, t) - _force_row(load_window, world, t)
        force_bias[world] = bias / float(wp.max(m, 1))
        # The least-squares share k (``share``) of the load's second differences, over the whole window ...
        s_el = float(0.0)
        s_ll = float(0.0)
        for t in range(first + 1, taps - 1):
            dl = _second_difference(load_window, world, t)
            s_el += wp.dot(_second_difference(window, world, t) - dl, dl)
            s_ll += wp.dot(dl, dl)
        share = wp.where(s_ll > 1.0e-12, s_el / wp.max(s_ll, 1.0e-12), 0.0)
        # ... then the median of the residuals' squared norms (the two middle ones of an even count, ranked with ties
        # broken by time): white noise reaches every reading, a contact's transient only the two or three around it.
        n = wp.max(m - 2, 0)
        low = float(0.0)
        high = float(0.0)
        for i in range(first + 1, taps - 1):
            qi = _unexplained_sq(window, load_window, world, i, share)
            rank = int(0)
            for j in range(first + 1, taps - 1):
                qj = _unexplained_sq(window, load_window, world, j, share)
                if qj < qi or (qj == qi and j < i):
                    rank += 1
            if rank == (n - 1) // 2:
                low = qi
            if rank == n // 2:
                high = qi
        force_noise[world] = 0.5 * (low + high) / wp.static(6.0 * CHI2_3_MEDIAN)
    noise_variance = force_noise[world]
    b = force_bias[world]
    c_noise = 1.0 / (1.0 + noise_variance / (noise_ref * noise_ref))
    c_drift = 1.0 / (1.0 + wp.dot(b, b) / (bias_ref * bias_ref))
    confidence[world, 1] = c_noise * c_drift


@wp.kernel
def lidar_stats_kernel(
    # Model:
    beams_per_row: int,
    beam_directions: wp.array[wp.vec3],
    noise: wp.vec2,
    # Data in:
    ranges: wp.array2d[float],
    valid: wp.array2d[float],
    world_mask: wp.array[wp.int32],
    # Data out:
    stats: wp.array3d[float],
    confidence: wp.array2d[float],
):
    world = wp.tid()
    if masked_out(world_mask, world):
        return
    beams = ranges.shape[1]
    count = float(0.0)
    s = float(0.0)
    s2 = float(0.0)
    gaps = float(0.0)
    g = float(0.0)
    g2 = float(0.0)
    triples = float(0.0)
    consistent = float(0.0)
    tolerance = wp.static(LIDAR_CONSISTENCY * math.sqrt(6.0))
    for i in range(beams):
        if valid[world, i] > 0.0:
            r = ranges[world, i]
            count += 1.0
            s += r
            s2 += r * r
            j = i + 1
            if j < beams and j % beams_per_row != 0 and valid[world, j] > 0.0:
                gap = wp.length(ranges[world, j] * beam_directions[j] - r * beam_directions[i])
                gaps += 1.0
                g += gap
                g2 += gap * gap
                if i % beams_per_row != 0 and valid[world, i - 1] > 0.0:
                    triples += 1.0
                    curvature = ranges[world, i - 1] - 2.0 * r + ranges[world, j]
                    if wp.abs(curvature) <= tolerance * (noise[0] + noise[1] * r):
                        consistent += 1.0
    mean = s / wp.max(count, 1.0)
    variance = wp.max(s2 / wp.max(count, 1.0) - mean * mean, 0.0)
    uniformity = float(0.0)
    if gaps >= 2.0:
        gm = g / gaps
        cv2 = wp.max(g2 / gaps - gm * gm, 0.0) / wp.max(gm * gm, 1.0e-12)
        uniformity = 1.0 / (1.0 + cv2)
    stats[world, 2, 0] = mean
    stats[world, 2, 1] = variance
    stats[world, 2, 2] = wp.static(_GAUSS_ENTROPY) + 0.5 * wp.log(variance + 1.0e-12)
    stats[world, 2, 3] = uniformity
    confidence[world, 2] = count / float(beams) * wp.where(triples > 0.0, consistent / wp.max(triples, 1.0), 1.0)


class SignalQuality:
    """The statistics and confidences of every world and modality (see the module docstring).

    Args:
        world_count: Worlds.
        confidence: ``(world_count, 3)`` array whose columns 1 (c_force) and 2 (c_lidar) the updates write.
        device: Warp device.
        force_noise_ref: Per-channel force noise σ at which c_force's noise factor is 1/2 [N].
        force_bias_ref: Force bias at which c_force's drift factor is 1/2 [N].
        lidar_noise: The lidar's nominal range noise σ = a + b r [m, -], against which c_lidar tests a scan.
    """

    def __init__(
        self,
        world_count: int,
        confidence: wp.array,
        *,
        device,
        force_noise_ref: float = FORCE_NOISE_REF,
        force_bias_ref: float = FORCE_BIAS_REF,
        lidar_noise: tuple[float, float] = RANGE_NOISE,
    ):
        if confidence.shape != (world_count, 3):
            raise ValueError(f"confidence must have shape ({world_count}, 3), got {confidence.shape}")
        if force_noise_ref <= 0.0 or force_bias_ref <= 0.0:
            raise ValueError("force_noise_ref and force_bias_ref must be positive")
        if min(lidar_noise) < 0.0 or max(lidar_noise) <= 0.0:
            raise ValueError(f"lidar_noise must be non-negative and not all zero, got {lidar_noise}")
        self.world_count = world_count
        self.device = device
        self.confidence = confidence
        self.force_noise_ref = force_noise_ref
        self.force_bias_ref = force_bias_ref
        self.lidar_noise = wp.vec2(*lidar_noise)
        self.stats = wp.zeros((world_count, 3, STAT_COUNT), dtype=float, device=device)
        """``[μ, σ², H, q]`` per world and modality (vision, force, lidar), shape ``(world_count, 3, 4)``."""
        self.force_bias = wp.zeros(world_count, dtype=wp.vec3, device=device)
        """The F/T sensor's force bias [N] tared in the episode's first window (c_force's drift), sensor frame,
        shape ``(world_count,)``."""
        self.force_noise = wp.zeros(world_count, dtype=float, device=device)
        """The F/T sensor's per-channel white-noise variance [N²] tared in the same window (c_force's noise),
        shape ``(world_count,)``."""
        self._structure = wp.array(_structure_laplacian(), dtype=float, device=device)
        self._sums = wp.zeros((world_count, 4), dtype=float, device=device)
        self._histogram = wp.zeros((world_count, HISTOGRAM_BINS), dtype=float, device=device)
        self._no_mask = wp.zeros(0, dtype=wp.int32, device=device)

    def update_vision(self, image: wp.array, *, world_mask: wp.array | None = None) -> None:
        """From a learning-view image ``(world_count, C, H, W)`` in [0, 1] (C = 3 colour, or 1), in every world or
        in those where ``world_mask`` (int32) is 1."""
        mask = world_mask if world_mask is not None else self._no_mask
        wp.launch_tiled(
            vision_sums_kernel,
            dim=[self.world_count],
            inputs=[self._structure, image, mask],
            outputs=[self._sums, self._histogram],
            block_dim=BLOCK_DIM,
            device=self.device,
        )
        wp.launch(
            vision_stats_kernel,
            dim=self.world_count,
            inputs=[image.shape[2] * image.shape[3], self._sums, self._histogram, mask, self.stats],
            device=self.device,
        )

    def update_force(self, window: wp.array, load_window: wp.array, reading_count: wp.array) -> None:
        """From the F/T sensor's window ``(world_count, T, 6)`` [N, N·m], its tool load ``(world_count, T, 3)`` [N] and
        its readings since the episode began ``(world_count,)`` int32 (``force_torque.WristForceTorque``)."""
        wp.launch(
            force_stats_kernel,
            dim=self.world_count,
            inputs=[self.force_noise_ref, self.force_bias_ref, window, load_window, reading_count],
            outputs=[self.stats, self.force_bias, self.force_noise, self.confidence],
            device=self.device,
        )

    def update_lidar(
        self,
        ranges: wp.array,
        valid: wp.array,
        beam_directions: wp.array,
        beams_per_row: int,
        *,
        world_mask: wp.array | None = None,
    ) -> None:
        """From a scan: ranges and validity ``(world_count, beams)`` and the beam directions ``(beams,)``."""
        mask = world_mask if world_mask is not None else self._no_mask
        wp.launch(
            lidar_stats_kernel,
            dim=self.world_count,
            inputs=[beams_per_row, beam_directions, self.lidar_noise, ranges, valid, mask],
            outputs=[self.stats, self.confidence],
            device=self.device,
        )
