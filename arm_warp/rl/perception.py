"""Perception of the method (§2.2–2.4): encoders, c_vision (eq. 4), g_SNR and attention (eqs. 6–7), the fusion
(eq. 9), the cross-modal InfoNCE loss (eq. 8) and the pose heads.

* **Encoders** — f_v: a small CNN on the learning view (depth as relief about the view's median depth, optionally
  RGB as three more channels, and the pixel coordinates) whose last feature map is a set of tokens, summarised per
  channel by its spatial-softmax keypoint and its mean; f_f:
  an MLP on the F/T window; f_l: an MLP on the lidar scan (ranges and validity). Each gives a feature of
  ``feature_dim``.
* **c_vision (eq. 4)** — ``σ(W_vᵀ · mean_k [Softmax(F Fᵀ / √d) F]_k)``: the self-attention of the CNN's tokens
  F (k over tokens), pooled and projected by a learned vector W_v. Occlusion and blur change the token
  structure, hence the attention and c_vision. It is trained to predict how accurate the vision-only pose head is
  (target ``exp(-e_v / POSE_SCALE)``, e_v that head's position error) — the method leaves its training signal open;
  this makes c_vision a calibrated confidence.
* **g_SNR (eq. 6) and β (eq. 7)** — per modality an MLP over its four statistics ``[μ, σ², H, q]`` (the
  ``quality`` group, with σ² log-compressed) gives SNR_i; ``β = softmax(SNR / τ)``, τ = 0.1. The MLPs' output layers
  start at zero, so β starts at 1/3 for every modality.
* **Fusion (eq. 9)** — ``f̂ = Σ_i β_i f_i``; with attention off (``no_attn``) the features are concatenated and
  projected instead (simple splicing). The policy's gains α act through the reward (eq. 5) and the action (eq. 2).
  With ``gain_fusion`` (Figure 1's "the gain parameters feedback adjust the modal fusion weights at the next
  moment", not eq. 9) the previous gains (the ``gains`` group) modulate the weights, ``w_i = β_i α_i / Σ_j β_j α_j``,
  or scale each block of the concatenation.
* **InfoNCE (eq. 8)** — projections z_v, z_f (unit norm) of f_v and f_f; logits ``z_v z_fᵀ / κ``, κ = 0.07; the
  positives of sample i are the samples holding the same object (``object_id``), so with distinct objects it is
  the standard InfoNCE over the diagonal.
* **Pose heads** — the target's position in the camera frame from f̂ (the learner's estimate, scored in mm), its
  orientation there from f̂ (a rotation from the 6-D representation of Zhou et al., "On the continuity of rotation
  representations in neural networks", 2019, scored in degrees as the smallest angle to the true orientation under
  the object's symmetry, ``object_symmetry``; its loss is ``1 − cos`` of that angle), and a position from each
  modality's own feature; R_modality,i of eq. 5 is that head's accuracy, ``exp(-e_i / POSE_SCALE)``. Their
  losses count only the samples whose target the camera's rays reach (the env's ``visibility`` group; behind an
  occluder still counts): where none do, no image holds the label, and those residuals swamp the rest — on the
  offline probe (``results/perception/probe_encoders.md``) the encoder reached 89 mm on frames in view trained on
  those alone, against 112 mm trained on every frame.
"""

from __future__ import annotations

import functools
import math

import torch
import torch.nn.functional as F
from torch import nn

from ..sim.scene import SYMMETRY_AXIAL, SYMMETRY_CUBE, SYMMETRY_NONE, SYMMETRY_SQUARE

MODALITIES = ("vision", "force", "lidar")
TEMPERATURE = 0.1
"""τ of eq. 7."""
KAPPA = 0.07
"""κ of eq. 8."""
RELIEF_SCALE = 10.0
"""Depth relief is fed to f_v in units of 0.1 m [1/m]."""
POSE_SCALE = 0.05
"""Position error at which a pose head's accuracy reward exp(-e / scale) is 1/e [m]."""


def symlog(x: torch.Tensor) -> torch.Tensor:
    """``sign(x) ln(1 + |x|)``: the identity near 0, logarithmic in the tails, odd."""
    return torch.sign(x) * torch.log1p(x.abs())


def visible(visibility: torch.Tensor) -> torch.Tensor:
    """Whether the camera's rays reach the target, from the env's ``visibility`` group (B, 2), (B,) bool."""
    return visibility[:, 0] > 0.0


def rotation_from_6d(x: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (B, 3, 3) from 6-D vectors (B, 6): the Gram–Schmidt frame of their two 3-vectors, as
    columns."""
    a = F.normalize(x[:, :3], dim=-1)
    b = F.normalize(x[:, 3:] - (a * x[:, 3:]).sum(-1, keepdim=True) * a, dim=-1)
    return torch.stack([a, b, torch.cross(a, b, dim=-1)], dim=-1)


def quaternion_matrix(q: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (B, 3, 3) of unit quaternions (B, 4) in Warp's order (x, y, z, w)."""
    x, y, z, w = F.normalize(q, dim=-1).unbind(-1)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def _cube_group() -> torch.Tensor:
    """The cube's 24 rotations (signed permutation matrices of determinant 1), the identity first, (24, 3, 3)."""
    import itertools

    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = torch.zeros(3, 3)
            for row, (col, sign) in enumerate(zip(perm, signs, strict=True)):
                m[row, col] = sign
            if torch.det(m) > 0:
                out.append(m)
    return torch.stack(out)


CUBE_GROUP = _cube_group()
SYMMETRY_MEMBERS = torch.stack(
    [
        torch.arange(24) == 0,  # none: the identity
        torch.arange(24) == 0,  # axial: handled apart
        CUBE_GROUP[:, 2, 2].abs() == 1.0,  # the square prism: the rotations that keep its axis
        torch.ones(24, dtype=torch.bool),  # the cube
    ]
)
"""Which of the cube's rotations belong to each symmetry class (``scene.SYMMETRY_*``), (4, 24) bool."""
assert SYMMETRY_MEMBERS[SYMMETRY_SQUARE].sum() == 8 and (SYMMETRY_NONE, SYMMETRY_CUBE) == (0, 3)


@functools.cache
def _symmetry_tables(device: torch.device, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """``CUBE_GROUP`` and ``SYMMETRY_MEMBERS`` on ``device``, copied once: a copy from the host inside a CUDA graph's
    capture is an error."""
    return CUBE_GROUP.to(device, dtype), SYMMETRY_MEMBERS.to(device)


def orientation_cosine(rotation: torch.Tensor, true_quaternion: torch.Tensor, symmetry: torch.Tensor) -> torch.Tensor:
    """Cosine of the orientation error (B,): of the smallest rotation angle from ``rotation`` (B, 3, 3) to the true
    orientation (B, 4) turned by any rotation of the object's symmetry ``symmetry`` (B,); for an axial object the angle
    between the axes (its z), either way round."""
    true = quaternion_matrix(true_quaternion)
    relative = rotation.transpose(1, 2) @ true
    group, members = _symmetry_tables(rotation.device, rotation.dtype)
    trace = torch.einsum("bij,sji->bs", relative, group)
    members = members[symmetry.long()]
    discrete = ((trace - 1.0) / 2.0).masked_fill(~members, -1.0).amax(dim=1)
    axial = (rotation[:, :, 2] * true[:, :, 2]).sum(-1).abs()
    return torch.where(symmetry == SYMMETRY_AXIAL, axial, discrete).clamp(-1.0, 1.0)


def orientation_error_deg(rotation: torch.Tensor, true_quaternion: torch.Tensor, symmetry: torch.Tensor):
    """The orientation error of ``orientation_cosine`` in degrees (B,)."""
    return torch.rad2deg(torch.acos(orientation_cosine(rotation, true_quaternion, symmetry)))


def _masked_mse(prediction: torch.Tensor, target: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """The mean squared error over the rows of weight 1 ((B,) of 0 and 1; 0 if none): with every weight 1, MSE."""
    per_row = (prediction - target).pow(2).flatten(1).mean(dim=1)
    return (per_row * weight).sum() / weight.sum().clamp(min=1.0)


def attention_weights(snr: torch.Tensor, gains: torch.Tensor | None = None, tau: float = TEMPERATURE) -> torch.Tensor:
    """β of eq. 7 (``softmax(snr / τ)`` over the last axis), modulated by the gains α: ``β α / Σ β α``."""
    beta = torch.softmax(snr / tau, dim=-1)
    if gains is None:
        return beta
    w = beta * gains.clamp(min=0.0)
    return w / w.sum(dim=-1, keepdim=True).clamp(min=1e-8)


def info_nce(z_a: torch.Tensor, z_b: torch.Tensor, labels: torch.Tensor | None = None, kappa: float = KAPPA):
    """Cross-modal InfoNCE of eq. 8 between unit-norm projections ``z_a`` and ``z_b`` (B, D).

    The positives of row i are the columns j with ``labels[j] == labels[i]`` (all of them share the numerator); with
    ``labels`` None only j = i. Returns the mean over rows of ``-log(Σ_pos exp(l_ij) / Σ_j exp(l_ij))``,
    ``l = z_a z_bᵀ / κ``.
    """
    logits = z_a @ z_b.T / kappa
    if labels is None:
        positive = torch.eye(len(z_a), dtype=torch.bool, device=z_a.device)
    else:
        positive = labels.reshape(-1, 1) == labels.reshape(1, -1)
    log_all = torch.logsumexp(logits, dim=1)
    log_pos = torch.logsumexp(logits.masked_fill(~positive, float("-inf")), dim=1)
    return (log_all - log_pos).mean()


def _mlp(inputs: int, hidden: int, outputs: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(inputs, hidden), nn.ELU(), nn.Linear(hidden, hidden), nn.ELU(), nn.Linear(hidden, outputs)
    )


class VisionEncoder(nn.Module):
    """f_v: a CNN on the learning view; returns the feature and the tokens of its last feature map.

    Input: the depth channel as relief, ``(d − d̄) · RELIEF_SCALE`` with d̄ the median of the image's valid pixels
    (0 where invalid), then any further channels (colour) as they come, then two channels of the pixel's image position
    (x, y in [-1, 1]; "CoordConv", Liu et al. 2018). In metres the whole view shifts with the arm's height while an
    object stands a few centimetres out of it; as relief it is the object that stands out. d̄ itself, the camera's
    distance to the scene, joins the feature. An offline probe on 26,880 grasp frames (32 worlds under random
    torques, 6 held out; Adam, batch 128, one CPU thread) put the held-out error on frames with the target in view at
    124 mm after 900 steps with this input against 155 mm on the raw metres (predicting the mean: 232 mm); with the
    mean for d̄, which the near gripper fingers pull, 142 mm at 600 steps where the median had 123.

    The feature is a projection of d̄ and of two summaries of the last map per channel: its **spatial-softmax
    keypoint** — the expected image position (x, y in [-1, 1]) under the softmax of the channel's activations over
    the map (Levine et al., "End-to-end training of deep visuomotor policies", 2016) — and its mean. A mean alone is
    blind to where in the image a response lies (the convolutions are translation-equivariant), so on its own it
    cannot say where the target is; the keypoints can. The convolutions pad by replicating the border: zero padding
    would put a step around every view, and the keypoints would settle on the frame.

    With ``flat`` the feature also reads the whole last map, flattened through a linear layer, LayerNorm and tanh
    (DrQ's encoder head, Yarats et al. 2021): how the responses lie beside one another — the directions of an
    object's edges — which the keypoints and the means pool away. On the offline probe's frames of the scripted grasp
    at the home yaw (``results/perception/probe_yaw.md``) it read the turn from the fingers' closing axis to the
    object's narrow side to 19° in view where the keypoints and means alone read 35°, and the position to 68 mm where
    they read 97.
    """

    def __init__(self, channels: int, height: int, width: int, feature_dim: int, flat: bool = False):
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(channels + 2, 32, 5, stride=2, padding=2, padding_mode="replicate"),
            nn.ELU(),
            nn.Conv2d(32, 64, 3, stride=2, padding=1, padding_mode="replicate"),
            nn.ELU(),
            nn.Conv2d(64, feature_dim, 3, stride=2, padding=1, padding_mode="replicate"),
            nn.ELU(),
        )
        self.register_buffer("pixels", _image_grid(height, width).T.reshape(1, 2, height, width), persistent=False)
        """Image position (x right, y down, in [-1, 1]) of each input pixel, (1, 2, height, width)."""
        rows, cols = height, width
        for _ in range(3):  # each convolution halves the map, rounding up (stride 2, "same" padding)
            rows, cols = (rows + 1) // 2, (cols + 1) // 2
        self.register_buffer("grid", _image_grid(rows, cols), persistent=False)
        """Image position of each token, (tokens, 2)."""
        self.flat = None
        if flat:
            self.flat = nn.Sequential(
                nn.Linear(rows * cols * feature_dim, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh()
            )
        self.out = nn.Linear((4 if flat else 3) * feature_dim + 1, feature_dim)

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        depth = image[:, :1]
        valid = depth > 0
        level = _valid_median(depth.flatten(1), valid.flatten(1))  # d̄, (B,)
        relief = (depth - level.view(-1, 1, 1, 1)) * valid * RELIEF_SCALE
        x = torch.cat([relief, image[:, 1:], self.pixels.expand(image.shape[0], -1, -1, -1)], dim=1)
        maps = self.conv(x)
        tokens = maps.flatten(2).transpose(1, 2)  # (B, tokens, d)
        keypoints = torch.softmax(tokens, dim=1).transpose(1, 2) @ self.grid  # (B, d, 2)
        summary = [keypoints.flatten(1), tokens.mean(dim=1), level.unsqueeze(-1)]
        if self.flat is not None:
            summary.append(self.flat(maps.flatten(1)))
        return self.out(torch.cat(summary, dim=-1)), tokens


def _valid_median(values: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Per row of ``values`` (B, N), the lower median of the entries where ``valid``, 0 where there is none; by
    sorting (the invalid last), so that it exports to ONNX, which has no median."""
    ordered = torch.sort(torch.where(valid, values, torch.full_like(values, float("inf"))), dim=1).values
    count = valid.sum(dim=1, keepdim=True)
    median = ordered.gather(1, ((count - 1).clamp(min=0) // 2)).squeeze(1)
    return torch.where(count.squeeze(1) > 0, median, torch.zeros_like(median))


def _image_grid(rows: int, cols: int) -> torch.Tensor:
    """(rows · cols, 2) image positions (x right, y down, in [-1, 1]) of a map's cells, row by row."""
    y, x = torch.meshgrid(torch.linspace(-1.0, 1.0, rows), torch.linspace(-1.0, 1.0, cols), indexing="ij")
    return torch.stack([x.flatten(), y.flatten()], dim=-1)


class Perception(nn.Module):
    """Encoders, confidence, attention fusion, projections and pose heads (see the module docstring).

    Args:
        image_shape: (channels, height, width) of the vision input (depth, plus RGB if used).
        wrench_shape: (window, 6) of the F/T input.
        lidar_shape: (2, beams) of the lidar input.
        feature_dim: Width of every modality's feature and of f̂.
        projection_dim: Width of the InfoNCE projections.
        attention: Fuse with SNR attention (eqs. 6, 7, 9); off: concatenate (``no_attn``).
        gain_fusion: The previous gains modulate the fusion (module docstring); off: eq. 9.
        tau: Temperature of eq. 7.
        symlog_inputs: f_f reads the wrench as ``symlog(x) = sign(x) ln(1 + |x|)`` of its newtons and newton-metres,
            and g_SNR each modality's mean μ so, instead of as they come (the wrench reaches tens of newtons, which
            saturates f_f's first layer and, through μ, the attention at τ = 0.1).
        flat_readout: f_v's feature also reads its last map flattened (``VisionEncoder``'s ``flat``).
    """

    def __init__(
        self,
        image_shape,
        wrench_shape,
        lidar_shape,
        *,
        feature_dim: int = 64,
        projection_dim: int = 32,
        attention: bool = True,
        gain_fusion: bool = False,
        tau: float = TEMPERATURE,
        symlog_inputs: bool = False,
        flat_readout: bool = False,
    ):
        super().__init__()
        self.symlog_inputs = symlog_inputs
        self.attention = attention
        self.gain_fusion = gain_fusion
        self.tau = tau
        self.feature_dim = feature_dim
        self.f_v = VisionEncoder(*image_shape, feature_dim, flat=flat_readout)
        self.f_f = _mlp(math.prod(wrench_shape), 128, feature_dim)
        self.f_l = _mlp(math.prod(lidar_shape), 128, feature_dim)
        self.w_v = nn.Linear(feature_dim, 1)
        """W_v of eq. 4."""
        self.g_snr = nn.ModuleList([_mlp(4, 32, 1) for _ in MODALITIES])
        """g_SNR of eq. 6, one per modality. Their output layers start at zero, so that the attention starts uniform
        (β = 1/3) and is learnt from there: at a default initialisation the SNRs differ by a few tenths, which τ = 0.1
        turns into weights near 0 and 1 that depend on the draw, and a first modality blind to the target — F/T,
        lidar — starves the others of gradient."""
        for g in self.g_snr:
            nn.init.zeros_(g[-1].weight)
            nn.init.zeros_(g[-1].bias)
        self.splice = nn.Linear(3 * feature_dim, feature_dim)
        """The concatenation's projection (``no_attn``)."""
        self.project_v = nn.Linear(feature_dim, projection_dim)
        self.project_f = nn.Linear(feature_dim, projection_dim)
        self.pose_fused = _mlp(feature_dim, 128, 3)
        self.orientation_fused = _mlp(feature_dim, 128, 6)
        self.pose_modality = nn.ModuleList([_mlp(feature_dim, 64, 3) for _ in MODALITIES])

    def forward(
        self,
        image: torch.Tensor,
        wrench: torch.Tensor,
        lidar: torch.Tensor,
        quality: torch.Tensor,
        gains: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Features, c_vision, SNRs, weights, f̂ and pose estimates of a batch.

        Args:
            image: (B, C, H, W). wrench: (B, T, 6). lidar: (B, 2, beams).
            quality: (B, 3, 4) statistics ``[μ, σ², H, q]`` per modality.
            gains: (B, 3) the previous α, read with ``gain_fusion`` only.
        """
        f_v, tokens = self.f_v(image)
        mean = quality[..., :1]
        if self.symlog_inputs:
            wrench, mean = symlog(wrench), symlog(mean)
        f_f = self.f_f(wrench.flatten(1))
        f_l = self.f_l(lidar.flatten(1))
        d = tokens.shape[-1]
        attention = torch.softmax(tokens @ tokens.transpose(1, 2) / math.sqrt(d), dim=-1)
        c_vision = torch.sigmoid(self.w_v((attention @ tokens).mean(dim=1))).squeeze(-1)
        stats = torch.cat([mean, torch.log1p(quality[..., 1:2].clamp(min=0.0)), quality[..., 2:]], -1)
        snr = torch.cat([g(stats[:, i]) for i, g in enumerate(self.g_snr)], dim=-1)
        features = torch.stack([f_v, f_f, f_l], dim=1)  # (B, 3, d)
        modulation = gains if self.gain_fusion else None
        if self.attention:
            weights = attention_weights(snr, modulation, self.tau)
            fused = (weights.unsqueeze(-1) * features).sum(dim=1)
        else:
            blocks = features if modulation is None else modulation.unsqueeze(-1) * features
            weights = torch.full_like(snr, 1.0 / len(MODALITIES)) if modulation is None else modulation
            fused = self.splice(blocks.flatten(1))
        return {
            "features": features,
            "c_vision": c_vision,
            "snr": snr,
            "weights": weights,
            "fused": fused,
            "z_vision": F.normalize(self.project_v(f_v), dim=-1),
            "z_force": F.normalize(self.project_f(f_f), dim=-1),
            **self.heads(fused, features),
        }

    def heads(self, fused: torch.Tensor, features: torch.Tensor) -> dict[str, torch.Tensor]:
        """Target position estimates from f̂ (B, 3) and from each modality's feature (B, 3, 3), and the target's
        orientation from f̂ (B, 3, 3)."""
        return {
            "pose": self.pose_fused(fused),
            "orientation": rotation_from_6d(self.orientation_fused(fused)),
            "pose_modality": torch.stack([h(features[:, i]) for i, h in enumerate(self.pose_modality)], dim=1),
        }

    def losses(
        self,
        out: dict,
        target_position: torch.Tensor,
        object_id: torch.Tensor | None = None,
        visible: torch.Tensor | None = None,
        *,
        target_orientation: torch.Tensor | None = None,
        symmetry: torch.Tensor | None = None,
    ) -> dict:
        """The perception losses of a batch: pose (fused and per modality, MSE on position [m²], over the samples of
        ``visible`` (B,) bool, by default all), orientation (``1 − cos`` of the fused estimate's error against
        ``target_orientation`` (B, 4) under ``symmetry`` (B,), over the same samples; 0 without them), InfoNCE
        (eq. 8), and c_vision's calibration against the vision head's accuracy (over all samples: out of view,
        c_vision should be low)."""
        error_v = (out["pose_modality"][:, 0] - target_position).norm(dim=-1).detach()
        weight = torch.ones_like(error_v) if visible is None else visible.float()
        per_modality = target_position.unsqueeze(1).expand(-1, 3, -1)
        orientation = torch.zeros((), device=target_position.device)
        if target_orientation is not None:
            cosine = orientation_cosine(out["orientation"], target_orientation, symmetry)
            orientation = ((1.0 - cosine) * weight).sum() / weight.sum().clamp(min=1.0)
        return {
            "orientation": orientation,
            "pose": _masked_mse(out["pose"], target_position, weight),
            "pose_modality": _masked_mse(out["pose_modality"], per_modality, weight),
            "contrastive": info_nce(out["z_vision"], out["z_force"], object_id),
            "confidence": F.binary_cross_entropy(out["c_vision"], torch.exp(-error_v / POSE_SCALE)),
        }

    @staticmethod
    def modality_rewards(out: dict, target_position: torch.Tensor) -> torch.Tensor:
        """R_modality of eq. 5 per modality: ``exp(-e_i / POSE_SCALE)``, e_i the modality head's error, (B, 3)."""
        error = (out["pose_modality"] - target_position.unsqueeze(1)).norm(dim=-1)
        return torch.exp(-error / POSE_SCALE)
