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
learned, eq. 4): ``c_force = 1 / (1 + σ²_F / FORCE_VARIANCE_REF)`` from the force variance, and ``c_lidar`` the share
of valid returns.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from .frames import masked_out

wp.set_module_options({"enable_backward": False})

VISION, FORCE, LIDAR = 0, 1, 2
"""Row of each modality in ``stats``."""
STAT_COUNT = 4
"""μ, σ², H, q."""
HISTOGRAM_BINS = wp.constant(16)
FORCE_VARIANCE_REF = 1.0
"""Force variance at which c_force is 1/2 [N²]."""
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


@wp.kernel
def force_stats_kernel(
    variance_ref: float,
    window: wp.array3d[float],
    stats: wp.array3d[float],
    confidence: wp.array2d[float],
):
    world = wp.tid()
    taps = window.shape[1]
    mean = wp.vec3(0.0)
    for t in range(taps):
        mean += wp.vec3(window[world, t, 0], window[world, t, 1], window[world, t, 2])
    mean = mean / float(taps)
    variance = float(0.0)
    for t in range(taps):
        d = wp.vec3(window[world, t, 0], window[world, t, 1], window[world, t, 2]) - mean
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
    confidence[world, 1] = 1.0 / (1.0 + variance / variance_ref)


@wp.kernel
def lidar_stats_kernel(
    beams_per_row: int,
    beam_directions: wp.array[wp.vec3],
    ranges: wp.array2d[float],
    valid: wp.array2d[float],
    world_mask: wp.array[wp.int32],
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
    confidence[world, 2] = count / float(beams)


class SignalQuality:
    """The statistics of every world and modality (see the module docstring).

    Args:
        world_count: Worlds.
        confidence: ``(world_count, 3)`` array whose columns 1 (c_force) and 2 (c_lidar) the updates write.
        device: Warp device.
        force_variance_ref: Force variance at which c_force is 1/2 [N²].
    """

    def __init__(
        self, world_count: int, confidence: wp.array, *, device, force_variance_ref: float = FORCE_VARIANCE_REF
    ):
        if confidence.shape != (world_count, 3):
            raise ValueError(f"confidence must have shape ({world_count}, 3), got {confidence.shape}")
        if force_variance_ref <= 0.0:
            raise ValueError("force_variance_ref must be positive")
        self.world_count = world_count
        self.device = device
        self.confidence = confidence
        self.force_variance_ref = force_variance_ref
        self.stats = wp.zeros((world_count, 3, STAT_COUNT), dtype=float, device=device)
        """``[μ, σ², H, q]`` per world and modality (vision, force, lidar), shape ``(world_count, 3, 4)``."""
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

    def update_force(self, window: wp.array) -> None:
        """From the F/T window ``(world_count, T, 6)``."""
        wp.launch(
            force_stats_kernel,
            dim=self.world_count,
            inputs=[self.force_variance_ref, window],
            outputs=[self.stats, self.confidence],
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
            inputs=[beams_per_row, beam_directions, ranges, valid, mask],
            outputs=[self.stats, self.confidence],
            device=self.device,
        )
