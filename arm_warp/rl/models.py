"""Actor and critic of DPG-DDPG (eqs. 1–2), their target networks and the soft update (Lillicrap et al. 2015).

The state of eq. 1 is ``s_t = [θ, θ̇, p_ee, v_ee, c_vision, c_force, c_lidar, f̂]``: the ``proprio`` group (joint
angles and speeds, TCP pose and twist), the three confidences and the fused perception feature; after ``proprio``
comes the ``gripper`` group (the fingers' closure and the command), which eq. 1 leaves out but without which no
critic can tell a held object from a missed one. The actor maps it to the action of eq. 2, ``a = [τ (6), α (3)]``
(plus a gripper command when the env has one): τ through tanh, in [-1, 1] — the env scales it to the UR5e's torque
limits — and α through a softmax, so the gains are positive and sum to 1. With ``fixed_gains`` (the ``no_dpg``
variant) α is exactly 1/3 each; with a ``gain_floor`` φ > 0, ``α = φ + (1 − 3φ) softmax(·)``, so that no modality's
gain falls below φ. The critic is Q(s, a): one MLP on the state and the action, or several (clipped double-Q).
"""

from __future__ import annotations

import torch
from torch import nn

from ..sim.actuation import GAINS, TORQUES

FINAL_INIT = 3e-3
"""Bound of the uniform initialisation of the actor's and critic's output layers (Lillicrap et al. 2015, §7)."""


def mlp(inputs: int, hidden_dims, outputs: int) -> nn.Sequential:
    """Linear–LayerNorm–ELU layers; the output layer drawn from U(±``FINAL_INIT``), as DDPG does, so that the first
    actions are near zero torque and the first Q estimates near zero, with an action gradient that is near zero
    too: a critic at its default initialisation has a random but state-independent slope in the action, which the
    actor follows into saturated torques before the critic has learnt anything."""
    layers, width = [], inputs
    for h in hidden_dims:
        layers += [nn.Linear(width, h), nn.LayerNorm(h), nn.ELU()]
        width = h
    final = nn.Linear(width, outputs)
    nn.init.uniform_(final.weight, -FINAL_INIT, FINAL_INIT)
    nn.init.uniform_(final.bias, -FINAL_INIT, FINAL_INIT)
    layers.append(final)
    return nn.Sequential(*layers)


def gains_of(logits: torch.Tensor, floor: float = 0.0) -> torch.Tensor:
    """α on the simplex from its logits: ``floor + (1 − 3 floor) softmax(logits)``, each gain at least ``floor``."""
    gains = torch.softmax(logits, dim=-1)
    return floor + (1.0 - GAINS * floor) * gains if floor else gains


def squash(raw: torch.Tensor, *, fixed_gains: bool, gripper: bool, gain_floor: float = 0.0) -> torch.Tensor:
    """Pre-activation actor outputs (B, 9 or 10) to the action of eq. 2: tanh torques, softmax gains, tanh gripper."""
    torques = torch.tanh(raw[:, :TORQUES])
    if fixed_gains:
        gains = torch.full_like(raw[:, TORQUES : TORQUES + GAINS], 1.0 / GAINS)
    else:
        gains = gains_of(raw[:, TORQUES : TORQUES + GAINS], gain_floor)
    parts = [torques, gains]
    if gripper:
        parts.append(torch.tanh(raw[:, TORQUES + GAINS :]))
    return torch.cat(parts, dim=-1)


class Actor(nn.Module):
    """π(s) → [τ, α] (eq. 2).

    Args:
        state_dim: Width of s.
        action_dim: 9 (torques, gains) or 10 (and the gripper command).
        hidden_dims: Hidden layers.
        fixed_gains: Hold α at 1/3 (``no_dpg``).
        gain_floor: The least gain of each modality, in [0, 1/3) (``AlgorithmConfig.gain_floor``).
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        *,
        hidden_dims=(256, 256),
        fixed_gains: bool = False,
        gain_floor: float = 0.0,
    ):
        super().__init__()
        if action_dim not in (TORQUES + GAINS, TORQUES + GAINS + 1):
            raise ValueError(f"action_dim must be 9 or 10, got {action_dim}")
        if not 0.0 <= gain_floor < 1.0 / GAINS:
            raise ValueError(f"gain_floor must lie in [0, 1/3), got {gain_floor}")
        self.net = mlp(state_dim, hidden_dims, action_dim)
        self.fixed_gains = fixed_gains
        self.gain_floor = gain_floor
        self.gripper = action_dim == TORQUES + GAINS + 1

    def raw(self, state: torch.Tensor) -> torch.Tensor:
        """Outputs before tanh and softmax (exploration noise is added here)."""
        return self.net(state)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return squash(self.raw(state), fixed_gains=self.fixed_gains, gripper=self.gripper, gain_floor=self.gain_floor)

    def explore(
        self, state: torch.Tensor, noise: torch.Tensor | float, *, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Exploratory actions: ``noise`` (B, action_dim; a float: white Gaussian noise of that std, drawn from
        ``generator``) added to the torques (and gripper) in action space, clipped to [-1, 1] as in DDPG, and to the
        gain logits, so the gains stay on the simplex. Noise before the tanh would vanish wherever the actor
        saturates."""
        raw = self.raw(state)
        action = squash(raw, fixed_gains=self.fixed_gains, gripper=self.gripper, gain_floor=self.gain_floor)
        if not torch.is_tensor(noise):
            noise = noise * torch.randn(action.shape, generator=generator, device=action.device)
        action = (action + noise).clamp(-1.0, 1.0)
        if not self.fixed_gains:
            logits = raw[:, TORQUES : TORQUES + GAINS] + noise[:, TORQUES : TORQUES + GAINS]
            action[:, TORQUES : TORQUES + GAINS] = gains_of(logits, self.gain_floor)
        else:
            action[:, TORQUES : TORQUES + GAINS] = 1.0 / GAINS
        return action

    def uniform(self, batch: int, device, *, generator: torch.Generator | None = None) -> torch.Tensor:
        """Warm-up actions, drawn from ``generator``: torques (and gripper) uniform in [-1, 1], gains of standard normal
        logits."""
        action = torch.empty(batch, self.net[-1].out_features, device=device).uniform_(-1.0, 1.0, generator=generator)
        logits = torch.randn(batch, GAINS, device=device, generator=generator)
        gains = gains_of(logits, self.gain_floor) if not self.fixed_gains else 1.0 / GAINS
        action[:, TORQUES : TORQUES + GAINS] = gains
        return action


class ExplorationNoise:
    """Per-world exploration noise in action space: an Ornstein–Uhlenbeck process sampled at the control step, as
    DDPG's (Lillicrap et al. 2015, §7: θ = 0.15), ``n ← (1 − θ) n + σ √(1 − (1 − θ)²) ε``, whose stationary std is σ
    and whose lag-k autocorrelation is (1 − θ)^k; θ = 1 is white noise. Each world draws its own σ, uniform in
    [``std_min``, ``std_max``], at every episode start, as FastTD3 does (Seo et al. 2025), so that at any time some
    worlds explore far and some act nearly greedily, and its process starts from the stationary N(0, σ²).

    Why correlated: the joint drives are damped (``EnvConfig.motor_no_load_speed``: a command sets a speed, the big
    joints' time constant a few control steps), so white noise of std 0.1 averages out over an episode to a random walk
    of ~0.1 rad; noise that persists for ~1/θ steps moves the arm along its correlation time instead.

    Args:
        num_envs: Worlds. action_dim: Width of the action.
        std_min, std_max: Range of the per-world stationary std [-, action units].
        theta: Mean-reversion rate per control step, in (0, 1].
        device: Where the state lives.
        generator: Where every draw comes from (a run's own stream); None: torch's global one.
    """

    def __init__(
        self,
        num_envs: int,
        action_dim: int,
        *,
        std_min: float,
        std_max: float,
        theta: float,
        device,
        generator: torch.Generator | None = None,
    ):
        if not 0.0 <= std_min <= std_max:
            raise ValueError(f"exploration std range must satisfy 0 <= min <= max, got [{std_min}, {std_max}]")
        if not 0.0 < theta <= 1.0:
            raise ValueError(f"noise theta must lie in (0, 1], got {theta}")
        self.std_min, self.std_max, self.theta = std_min, std_max, theta
        self.generator = generator
        self.std = torch.empty(num_envs, 1, device=device)
        """Each world's stationary std σ, (num_envs, 1)."""
        self.state = torch.zeros(num_envs, action_dim, device=device)
        self.reset(torch.ones(num_envs, dtype=torch.bool, device=device))

    def reset(self, mask: torch.Tensor) -> None:
        """New σ and a fresh stationary start for the worlds of ``mask`` (bool, (num_envs,)), as at an episode's
        start."""
        mask = mask.unsqueeze(-1)
        std = torch.empty_like(self.std).uniform_(self.std_min, self.std_max, generator=self.generator)
        self.std.copy_(torch.where(mask, std, self.std))
        self.state.copy_(torch.where(mask, self.std * self._normal(), self.state))

    def _normal(self) -> torch.Tensor:
        """Standard normal draws shaped like the state."""
        return torch.randn(self.state.shape, generator=self.generator, device=self.state.device)

    def sample(self) -> torch.Tensor:
        """The noise of this step, (num_envs, action_dim); the process's own state, updated in place (the caller adds
        it to the action, a new tensor, so no stored action changes with it)."""
        keep = 1.0 - self.theta
        innovation = self._normal().mul_(self.std).mul_((1.0 - keep * keep) ** 0.5)
        return self.state.mul_(keep).add_(innovation)


class Critic(nn.Module):
    """Q(s, a): ``count`` heads, each an MLP on the state and the action, drawn one after the other.

    A head outputs Q itself, or with ``bins`` ≥ 2 the logits of a categorical distribution of Q over ``bins`` evenly
    spaced values spanning ``value_range`` (``support``; C51, Bellemare et al. 2017), whose expectation is Q.
    ``forward`` returns every head's Q, (count, B); ``lowest`` the least of them, (B,) — with one head, its value
    (DDPG), with two or more the clipped double-Q of TD3 (Fujimoto et al. 2018)."""

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        *,
        hidden_dims=(256, 256),
        count: int = 1,
        bins: int = 0,
        value_range: tuple[float, float] = (-10.0, 30.0),
    ):
        super().__init__()
        if count < 1:
            raise ValueError(f"a critic needs at least one head, got {count}")
        if bins == 1 or bins < 0 or not value_range[0] < value_range[1]:
            raise ValueError(
                f"a categorical critic needs 2 or more bins over a range low < high, got {bins}, {value_range}"
            )
        self.bins = bins
        self.heads = nn.ModuleList(mlp(state_dim + action_dim, hidden_dims, bins or 1) for _ in range(count))
        self.register_buffer("support", torch.linspace(*value_range, max(bins, 2)), persistent=False)
        """The values of the bins, (bins,)."""

    def outputs(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Every head's output, (count, B, 1) or the logits (count, B, bins)."""
        x = torch.cat([state, action], dim=-1)
        return torch.stack([head(x) for head in self.heads])

    def values(self, outputs: torch.Tensor) -> torch.Tensor:
        """Q of ``outputs``, (count, B): the value, or the expectation of the distribution."""
        if not self.bins:
            return outputs.squeeze(-1)
        return (torch.softmax(outputs, dim=-1) * self.support).sum(dim=-1)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.values(self.outputs(state, action))

    def lowest(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self(state, action).amin(dim=0)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # A checkpoint of the one-head critic names its MLP ``net``: it is head 0.
        for key in [k for k in state_dict if k.startswith(prefix + "net.")]:
            state_dict[prefix + "heads.0." + key[len(prefix + "net.") :]] = state_dict.pop(key)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)


def project_distribution(
    probs: torch.Tensor, rewards: torch.Tensor, discounts: torch.Tensor, support: torch.Tensor
) -> torch.Tensor:
    """The distribution of ``r + d Z`` projected onto ``support`` (C51's projection): each probability of ``probs``
    (B, bins), at the value ``r + d z_j`` clamped to the support's range, is shared between the two bins around it in
    proportion to its distance from each. rewards, discounts: (B,)."""
    bins = support.numel()
    low, high = support[0], support[-1]
    step = (high - low) / (bins - 1)
    shifted = (rewards.unsqueeze(1) + discounts.unsqueeze(1) * support).clamp(low, high)
    position = (shifted - low) / step
    lower = position.floor().long().clamp(0, bins - 1)
    upper = (lower + 1).clamp(max=bins - 1)
    weight = position - lower.to(position.dtype)  # the share of the bin above
    out = torch.zeros_like(probs)
    out.scatter_add_(1, lower, probs * (1.0 - weight))
    out.scatter_add_(1, upper, probs * weight)
    return out


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging θ' ← τ θ + (1 − τ) θ' of parameters; buffers are copied."""
    targets, sources = list(target.parameters()), list(source.parameters())
    assert len(targets) == len(sources), "the target network must mirror its source"
    torch._foreach_lerp_(targets, sources, tau)  # one fused launch group, not one kernel per tensor
    for t, s in zip(target.buffers(), source.buffers(), strict=True):
        t.copy_(s)
