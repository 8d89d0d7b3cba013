"""Encoder candidates for the offline probe of f_v (``probe.py train --encoder NAME``).

The encoder candidates keep VisionEncoder's interface — constructor ``(channels, height, width, feature_dim)``, forward
``image (B, C, H, W) -> (feature (B, feature_dim), tokens (B, T, d))``, the input as VisionEncoder's (depth in metres
first, 0 where invalid, then any further channels), the tokens the last 10x8 map's, so that c_vision's attention is
unchanged:

* ``temp`` — VisionEncoder with a learnable inverse temperature per channel in the spatial softmax (Levine et al.
  2016), started sharp (``BETA0``).
* ``hires`` — keypoints from the 20x15 map of the second layer: a 3x3 stride-1 convolution to ``KEYPOINTS`` logit
  maps, a spatial softmax with learnable per-map inverse temperature; the third layer's 10x8 map still gives the tokens
  and the channel means (and its own tempered keypoints).
* ``hires_d`` — ``hires`` plus, per high-resolution keypoint, the expected depth relief and the expected validity under
  its softmax (what the keypoint "sees": the object's height above the scene and so its range).
* ``hires_d_gn`` — ``hires_d`` with GroupNorm (8 groups) after the first two convolutions.
* ``geo`` — a geometric pose prior: a target map on the 20x15 map of the second layer, its spatial-softmax keypoint
  (u, v) and the valid depth d under it, back-projected through the camera's pinhole, ``(u tan(h/2) d, −v tan(v/2) d,
  −(d + δ))`` with δ learned (the label is the object's frame, behind its visible surface); ``probe.py train`` adds the
  pose MLP's output to it as a residual, and with ``--aux-centroid`` a cross-entropy pulls the target map to a
  Gaussian of one cell's std about the centroid of the target's visible pixels. The feature also reads the prior,
  (u, v), d's relief and the base encoder's summaries.
* ``geo_fine`` — ``geo`` with the target map at the view's own 80x60 pixels: the 20x15 map reduced to
  ``FINE_CHANNELS`` by a 1x1 convolution, upsampled bilinearly, joined with the input and refined by two 3x3
  convolutions (a cell of ``geo`` is 30 mm at 0.55 m; a pixel is 7.5), the depth under it read pixel by pixel.
* ``seg`` — ``geo_fine`` whose target map is a mask: each pixel's logit, through a sigmoid, is the probability that
  the pixel shows the target, and the keypoint and its depth are the means under that mask normalised (the predicted
  mask's centroid), not under a softmax; ``probe.py train --aux-mask`` trains it on the camera's own mask of the
  target (its shape index), a label for each pixel where the pose gives three numbers a frame.

* ``flat`` — the base encoder whose feature also reads its last 10x8 map flattened (DrQ's head: linear, LayerNorm,
  tanh), so that the arrangement of the responses around the object (its edges' directions) reaches the feature:
  ``VisionEncoder``'s ``flat``, the learner's ``--flat-readout``. (The runs ``ori256_flat`` and ``yaw_home_flat``
  trained a subclass of their commits that drew the same layers' initial weights in another order.)

``--aux-mask`` works on every target map (``geo``'s cells read the share of each cell the target covers).
"""

from __future__ import annotations

import functools
import math

import torch
import torch.nn.functional as F
from torch import nn

from arm_warp.rl.perception import RELIEF_SCALE, VisionEncoder, _image_grid, _valid_median

BETA0 = 10.0
"""Initial inverse temperature of the learnable spatial softmaxes."""
KEYPOINTS = 32
"""High-resolution keypoint maps."""
FINE_CHANNELS = 8
"""Channels of the 20x15 map that ``geo_fine`` upsamples to the view."""


class SpatialSoftmax(nn.Module):
    """Expected image position of each channel under ``softmax(β_c · logits_c)`` over the map; β_c = exp(log β_c)
    learnable, started at ``beta0``. Returns keypoints (B, C, 2) and the attention maps (B, C, N)."""

    def __init__(self, channels: int, rows: int, cols: int, beta0: float = BETA0):
        super().__init__()
        self.log_beta = nn.Parameter(torch.full((channels,), math.log(beta0)))
        self.register_buffer("grid", _image_grid(rows, cols), persistent=False)

    def forward(self, maps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logits = maps.flatten(2) * self.log_beta.exp().view(1, -1, 1)  # (B, C, N)
        attention = torch.softmax(logits, dim=-1)
        return attention @ self.grid, attention


def _relief_input(module: nn.Module, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """VisionEncoder's input: the depth as relief about its valid median, further channels, pixel positions."""
    depth = image[:, :1]
    valid = depth > 0
    level = _valid_median(depth.flatten(1), valid.flatten(1))
    relief = (depth - level.view(-1, 1, 1, 1)) * valid * RELIEF_SCALE
    x = torch.cat([relief, image[:, 1:], module.pixels.expand(image.shape[0], -1, -1, -1)], dim=1)
    return x, level


def _halved(height: int, width: int, times: int) -> list[tuple[int, int]]:
    """(rows, cols) of the maps after each of ``times`` stride-2 "same" convolutions (rounding up)."""
    sizes, rows, cols = [], height, width
    for _ in range(times):
        rows, cols = (rows + 1) // 2, (cols + 1) // 2
        sizes.append((rows, cols))
    return sizes


def _stem_and_top(channels: int, feature_dim: int, norm: bool = False) -> tuple[nn.Sequential, nn.Sequential]:
    """VisionEncoder's three convolutions split after the second (its 20x15 map of 64 channels) and the third (the
    10x8 map of tokens); ``norm``: GroupNorm (8 groups) after each of the first two."""
    pad = {"padding_mode": "replicate"}
    n1, n2 = (nn.GroupNorm(8, 32), nn.GroupNorm(8, 64)) if norm else (nn.Identity(), nn.Identity())
    stem = nn.Sequential(
        nn.Conv2d(channels + 2, 32, 5, stride=2, padding=2, **pad),
        n1,
        nn.ELU(),
        nn.Conv2d(32, 64, 3, stride=2, padding=1, **pad),
        n2,
        nn.ELU(),
    )
    return stem, nn.Sequential(nn.Conv2d(64, feature_dim, 3, stride=2, padding=1, **pad), nn.ELU())


class TempEncoder(VisionEncoder):
    """VisionEncoder with a learnable per-channel inverse temperature in its spatial softmax."""

    def __init__(self, channels: int, height: int, width: int, feature_dim: int):
        super().__init__(channels, height, width, feature_dim)
        self.softmax = SpatialSoftmax(feature_dim, *_halved(height, width, 3)[-1])

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x, level = _relief_input(self, image)
        tokens = self.conv(x).flatten(2).transpose(1, 2)  # (B, tokens, d)
        keypoints, _ = self.softmax(tokens.transpose(1, 2))
        summary = torch.cat([keypoints.flatten(1), tokens.mean(dim=1), level.unsqueeze(-1)], dim=-1)
        return self.out(summary), tokens


class HiResEncoder(nn.Module):
    """Keypoints from the second layer's 20x15 map (see the module docstring); ``readout`` adds per keypoint the
    expected relief and validity under its softmax."""

    readout = False
    norm = False
    """GroupNorm (8 groups) after each of the first two convolutions."""

    def __init__(self, channels: int, height: int, width: int, feature_dim: int):
        super().__init__()
        self.stem, self.top = _stem_and_top(channels, feature_dim, self.norm)
        self.keypoint_logits = nn.Conv2d(64, KEYPOINTS, 3, stride=1, padding=1, padding_mode="replicate")
        self.register_buffer("pixels", _image_grid(height, width).T.reshape(1, 2, height, width), persistent=False)
        sizes = _halved(height, width, 3)
        self.hires_size = sizes[1]
        self.softmax_hi = SpatialSoftmax(KEYPOINTS, *sizes[1])
        self.softmax_top = SpatialSoftmax(feature_dim, *sizes[2])
        extra = 2 * KEYPOINTS if self.readout else 0
        self.out = nn.Linear(2 * KEYPOINTS + extra + 3 * feature_dim + 1, feature_dim)

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x, level = _relief_input(self, image)
        mid = self.stem(x)  # (B, 64, 15, 20)
        top = self.top(mid)
        tokens = top.flatten(2).transpose(1, 2)  # (B, 80, d)
        kp_hi, attention = self.softmax_hi(self.keypoint_logits(mid))  # (B, K, 2), (B, K, 300)
        kp_top, _ = self.softmax_top(top)
        parts = [kp_hi.flatten(1), kp_top.flatten(1), tokens.mean(dim=1), level.unsqueeze(-1)]
        if self.readout:
            # relief and validity pooled to the 20x15 map (4x4 cells, "same" rounding as the convolutions)
            relief, valid = x[:, :1], (image[:, :1] > 0).float()
            pooled = F.adaptive_avg_pool2d(torch.cat([relief, valid], 1), self.hires_size).flatten(2)  # (B, 2, 300)
            parts.append((attention @ pooled.transpose(1, 2)).flatten(1))  # (B, K*2)
        return self.out(torch.cat(parts, dim=-1)), tokens


class HiResReadoutEncoder(HiResEncoder):
    readout = True


class HiResReadoutNormEncoder(HiResEncoder):
    readout = True
    norm = True


class GeoEncoder(nn.Module):
    """The ``geo`` candidate (module docstring): ``forward`` returns (feature, tokens) as the others and leaves the
    back-projected prior of the batch in ``self.xyz`` (B, 3) [m], in the camera frame (x right, y up, z back)."""

    cell = 4
    """Pixels a side of one cell of the target map: 4 (the 20x15 map) or 1 (``geo_fine``: the view's own pixels)."""
    mask_readout = False
    """Read the keypoint under the map's sigmoid normalised (``seg``), not under its softmax."""

    def __init__(self, channels: int, height: int, width: int, feature_dim: int):
        super().__init__()
        from arm_warp.sensors.camera import FOV_DEG

        self.stem, self.top = _stem_and_top(channels, feature_dim)
        self.register_buffer("pixels", _image_grid(height, width).T.reshape(1, 2, height, width), persistent=False)
        rows, cols = _halved(height, width, 3)[1]
        if (height, width) != (4 * rows, 4 * cols):
            raise ValueError(f"{type(self).__name__} needs a view of 4x its 20x15 map, not {width}x{height}")
        if self.cell == 1:  # fine: the 20x15 map reduced, upsampled to the view and refined with the input
            self.reduce = nn.Conv2d(64, FINE_CHANNELS, 1)
            self.refine = nn.Sequential(
                nn.Conv2d(FINE_CHANNELS + channels + 2, 16, 3, padding=1, padding_mode="replicate"),
                nn.ELU(),
                nn.Conv2d(16, 1, 3, padding=1, padding_mode="replicate"),
            )
        else:
            self.target_logits = nn.Conv2d(64, 1, 3, stride=1, padding=1, padding_mode="replicate")
        rows, cols = height // self.cell, width // self.cell
        self.register_buffer("cell_size", torch.tensor([2.0 / cols, 2.0 / rows]), persistent=False)
        # cell centres in normalised image coordinates (x right, y down): a cell is cell x cell pixels
        y, x = torch.meshgrid(
            (torch.arange(rows) + 0.5) / rows * 2 - 1, (torch.arange(cols) + 0.5) / cols * 2 - 1, indexing="ij"
        )
        self.register_buffer("centres", torch.stack([x.flatten(), y.flatten()], -1), persistent=False)
        self.register_buffer(
            "tan_half", torch.tensor([math.tan(math.radians(f / 2)) for f in FOV_DEG]), persistent=False
        )
        self.log_beta = nn.Parameter(torch.tensor(math.log(BETA0)))
        self.behind = nn.Parameter(torch.tensor(0.03))
        self.softmax_top = SpatialSoftmax(feature_dim, *_halved(height, width, 3)[2])
        self.out = nn.Linear(3 * feature_dim + 1 + 3 + 2 + 1, feature_dim)
        self.xyz: torch.Tensor | None = None
        self.uv: torch.Tensor | None = None
        """The target map's keypoint of the batch (B, 2), x right and y down in [-1, 1]."""
        self.log_attention: torch.Tensor | None = None
        """The log of the target map's attention over the cells of the batch (B, cells)."""
        self.map_logits: torch.Tensor | None = None
        """The target map's logits of the batch (B, 1, rows, cols), before the softmax's inverse temperature."""

    def heatmap_loss(self, centroid: torch.Tensor, seen: torch.Tensor) -> torch.Tensor:
        """Cross-entropy of the last batch's target map against a Gaussian of one cell's std about ``centroid`` (B, 2),
        normalised image coordinates, over the rows where ``seen``."""
        offset = (self.centres.unsqueeze(0) - centroid.unsqueeze(1)) / self.cell_size
        wanted = torch.softmax(-0.5 * offset.pow(2).sum(-1), dim=-1)  # (B, cells)
        loss = -(wanted * self.log_attention).sum(-1)
        return loss[seen].sum() / seen.sum().clamp(min=1)

    def mask_loss(self, mask: torch.Tensor) -> torch.Tensor:
        """Binary cross-entropy of the last batch's target map, a logit per cell, against the share of each cell that
        ``mask`` (B, 1, H, W), 1 where a pixel shows the target, covers; class-balanced: the mean over the target's
        cells plus that over the rest, halved. The target fills ~1 % of a view (a median 39 of 4,800 pixels in view),
        so a plain mean is all background: it stayed at a constant guess's 0.068 for 500 steps."""
        covered = F.avg_pool2d(mask.float(), self.cell)
        logits = self.map_logits
        on = (covered * F.softplus(-logits)).sum() / covered.sum().clamp(min=1e-6)  # −log σ(l) on the target
        off = ((1 - covered) * F.softplus(logits)).sum() / (1 - covered).sum().clamp(min=1e-6)  # −log(1 − σ(l))
        return 0.5 * (on + off)

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x, level = _relief_input(self, image)
        mid = self.stem(x)
        top = self.top(mid)
        tokens = top.flatten(2).transpose(1, 2)
        if self.cell == 1:
            up = F.interpolate(self.reduce(mid), size=image.shape[2:], mode="bilinear", align_corners=False)
            logits = self.refine(torch.cat([up, x], dim=1))
        else:
            logits = self.target_logits(mid)
        self.map_logits = logits
        if self.mask_readout:  # the predicted mask, normalised: its centroid and mean depth
            mask = torch.sigmoid(logits.flatten(1))
            attention = mask / mask.sum(-1, keepdim=True).clamp(min=1e-6)
            self.log_attention = torch.log(attention.clamp(min=1e-12))
        else:
            self.log_attention = torch.log_softmax(logits.flatten(1) * self.log_beta.exp(), dim=-1)  # (B, cells)
            attention = self.log_attention.exp()
        uv = attention @ self.centres  # (B, 2)
        self.uv = uv
        depth = image[:, :1]
        valid = (depth > 0).float()
        depth_sum = F.avg_pool2d(depth * valid, self.cell).flatten(1)
        valid_sum = F.avg_pool2d(valid, self.cell).flatten(1)
        seen = (attention * valid_sum).sum(-1)  # the map's mass on valid depth
        d = torch.where(seen > 1e-3, (attention * depth_sum).sum(-1) / seen.clamp(min=1e-4), level)
        self.xyz = torch.stack(
            [uv[:, 0] * self.tan_half[0] * d, -uv[:, 1] * self.tan_half[1] * d, -(d + self.behind)], dim=-1
        )
        kp_top, _ = self.softmax_top(top)
        relief = (d - level).unsqueeze(-1)
        summary = [kp_top.flatten(1), tokens.mean(dim=1), level.unsqueeze(-1), self.xyz, uv, relief]
        return self.out(torch.cat(summary, dim=-1)), tokens


class FineGeoEncoder(GeoEncoder):
    """``geo_fine``: ``geo`` with its target map at the view's resolution (module docstring)."""

    cell = 1


class SegEncoder(FineGeoEncoder):
    """``seg``: ``geo_fine`` with its map read as a mask (module docstring)."""

    mask_readout = True


ENCODERS = {
    "base": VisionEncoder,
    "temp": TempEncoder,
    "hires": HiResEncoder,
    "hires_d": HiResReadoutEncoder,
    "hires_d_gn": HiResReadoutNormEncoder,
    "geo": GeoEncoder,
    "geo_fine": FineGeoEncoder,
    "seg": SegEncoder,
    "flat": functools.partial(VisionEncoder, flat=True),
}
"""The encoders ``train --encoder`` chooses from, by name."""
