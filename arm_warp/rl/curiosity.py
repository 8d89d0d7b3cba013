"""Prediction-error curiosity of the method (§2.5, eqs. 10–13), shaped like rsl_rl's RND extension.

A forward model f_φ(s, a) → s′ (an MLP on the normalised state and the action) is trained by the MSE of eq. 12.
Its error ``e_t = ‖f_φ(s_t, a_t) − s_{t+1}‖²`` (eq. 10, on the normalised next state, averaged over its
dimensions so the scale does not grow with the state's width) gives the intrinsic reward
``R_int = η (1 − exp(−β e_t))`` (eq. 11, η = 0.1, β = 1: 0 ≤ R_int < η), weighted by
``λ_t = λ0 exp(−δ · episode)`` (λ0 = 0.5, δ = 1e-4; eq. 13 and the algorithm box: ``R_total = R_ext + λ_t R_int``),
where *episode* counts the finished episodes of all worlds.

The module owns its state normaliser, its schedule and its optimiser, as ``rsl_rl.extensions.rnd`` does. The reward
is computed when a batch is sampled, with the current model, so the replay buffer never holds stale intrinsic
rewards; the normaliser is updated only in ``update`` (never under ``torch.inference_mode``).
"""

from __future__ import annotations

import math

import torch
from rsl_rl.modules import EmpiricalNormalization
from torch import nn

ETA = 0.1
"""η of eq. 11."""
BETA = 1.0
"""β of eq. 11."""
LAMBDA0 = 0.5
"""λ0 of eq. 13."""
DELTA = 1.0e-4
"""δ of eq. 13 [1/episode]."""


def intrinsic_reward(error: torch.Tensor, eta: float = ETA, beta: float = BETA) -> torch.Tensor:
    """Eq. 11: ``η (1 − exp(−β e))`` for a prediction error e ≥ 0."""
    return eta * (1.0 - torch.exp(-beta * error))


def curiosity_weight(episode: float, lambda0: float = LAMBDA0, delta: float = DELTA) -> float:
    """λ_t of eq. 13 after ``episode`` finished episodes."""
    return lambda0 * math.exp(-delta * episode)


class ForwardCuriosity(nn.Module):
    """f_φ with its normaliser, schedule and optimiser (see the module docstring).

    Args:
        state_dim: Width of s (the state the learner builds, eq. 1 plus the fused feature).
        action_dim: Width of a.
        hidden_dims: Hidden layers of f_φ.
        learning_rate: Adam's step for f_φ.
        eta, beta, lambda0, delta: The coefficients of eqs. 11 and 13.
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        *,
        hidden_dims=(256, 256),
        learning_rate: float = 1e-3,
        eta: float = ETA,
        beta: float = BETA,
        lambda0: float = LAMBDA0,
        delta: float = DELTA,
    ):
        super().__init__()
        layers, width = [], state_dim + action_dim
        for h in hidden_dims:
            layers += [nn.Linear(width, h), nn.ELU()]
            width = h
        layers.append(nn.Linear(width, state_dim))
        self.model = nn.Sequential(*layers)
        self.normalizer = EmpiricalNormalization(state_dim)
        self.eta, self.beta, self.lambda0, self.delta = eta, beta, lambda0, delta
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=learning_rate)

    def weight_at(self, episode):
        """λ_t after ``episode`` finished episodes (a float or a tensor, for no host read)."""
        if isinstance(episode, torch.Tensor):
            return self.lambda0 * torch.exp(-self.delta * episode)
        return curiosity_weight(episode, self.lambda0, self.delta)

    def error(self, state: torch.Tensor, action: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        """e_t of eq. 10 per sample, (B,)."""
        s, s_next = self.normalizer(state), self.normalizer(next_state)
        prediction = self.model(torch.cat([s, action], dim=-1))
        return (prediction - s_next).pow(2).mean(dim=-1)

    def intrinsic(self, state: torch.Tensor, action: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        """R_int of eq. 11 per sample, without gradient, (B,); ``weight_at`` gives its λ_t."""
        with torch.no_grad():
            return intrinsic_reward(self.error(state, action, next_state), self.eta, self.beta)

    def update(
        self,
        state: torch.Tensor,
        action: torch.Tensor,
        next_state: torch.Tensor,
        reduce_gradients=None,
        *,
        weight: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """One step of eq. 12 on a batch (the normaliser first takes in the batch's states, reduced over the ranks by
        rsl_rl's normaliser when distributed); ``reduce_gradients(params)`` averages the gradients over the ranks
        before the step; ``weight`` (B,) of 0 and 1 leaves samples out. Returns the loss."""
        self.normalizer.update(state)
        error = self.error(state, action, next_state)
        loss = error.mean() if weight is None else (error * weight).sum() / weight.sum().clamp(min=1.0)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if reduce_gradients is not None:
            reduce_gradients(self.model.parameters())
        self.optimizer.step()
        return loss.detach()
