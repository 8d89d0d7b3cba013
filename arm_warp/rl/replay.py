"""Replay of DPG-DDPG: rsl_rl's ring buffer on the training device, holding the raw observation groups compactly.

The learner trains its encoders, so the buffer keeps the sensor readings themselves, not features: for each
transition the groups of s_t, the action, the extrinsic reward, the done and termination flags, and the groups of
s_{t+1} (the final observation where the episode ended). Intrinsic rewards and the eq. 5 term are *not* stored:
they are computed when a batch is sampled, with the current curiosity model and pose heads, so none is stale.

``rsl_rl.storage.ReplayBuffer`` does the ring (capacity rounded down to whole env steps, overwriting the oldest);
this file says what goes in and how: depth as float16 (millimetre steps fit exactly up to 2 m; above, to 2 mm), colour
as uint8, the rest as float32. ``bytes_per_transition`` gives the memory: for the default groups (the 80×60 RGB-D
view, the asymmetric critic's privileged pose) 50,223 bytes — s_t 25,112 (proprio 100, gripper 8, depth 9,600, colour
14,400, wrench 384, lidar 488, quality 48, confidence 12, privileged pose 28, pose label 28, visibility 8, object 4,
its symmetry 4), s_{t+1} 25,068, action 36, reward 4, flags 3 (done, terminated, valid: a step the watchdog cut short
weighs nothing) — so the default 10^6 transitions take 50.2 GB whatever the world count (at 1024 worlds, 976 steps of
each world); with depth alone (``use_rgb`` off), 21,423 bytes and 21.4 GB.
"""

from __future__ import annotations

import torch
from rsl_rl.storage import ReplayBuffer
from tensordict import TensorDict

_STORED_DTYPE = {"depth": torch.float16, "rgb": torch.uint8}


def encode(obs: TensorDict, groups, *, copy: bool = True) -> TensorDict:
    """Compact copies of ``groups`` of ``obs`` for the buffer. ``copy=False`` leaves float32 groups uncopied, for
    tensors that are already the caller's own (not views of the env's arrays, which the next step overwrites)."""
    out = {}
    for name in groups:
        value = obs[name]
        if name == "rgb":
            value = (value * 255.0).round().to(torch.uint8)
        elif name in _STORED_DTYPE:
            value = value.to(_STORED_DTYPE[name])
        elif copy:
            value = value.clone()
        out[name] = value
    return TensorDict(out, batch_size=obs.batch_size, device=obs.device)


def decode(obs: TensorDict) -> TensorDict:
    """Float32 observations from the buffer's compact ones."""
    out = {}
    for name, value in obs.items():
        if name == "rgb":
            value = value.float() / 255.0
        elif name in _STORED_DTYPE:
            value = value.float()
        out[name] = value
    return TensorDict(out, batch_size=obs.batch_size, device=obs.device)


def bytes_per_transition(obs: TensorDict, groups, next_groups, action_dim: int) -> int:
    """Memory one stored transition takes: the groups of s_t and s_{t+1}, the action, the reward and three flags (done,
    terminated, valid)."""
    one = obs[:1]
    size = sum(v.element_size() * v.numel() for v in encode(one, groups).values())
    size += sum(v.element_size() * v.numel() for v in encode(one, next_groups).values())
    return size + 4 * action_dim + 4 + 3


class Replay(ReplayBuffer):
    """rsl_rl's ring buffer, sampling single transitions from a run's own ``generator`` (None: torch's global one), so
    that runs trained side by side draw their batches as each would alone.

    Args:
        num_envs: Worlds. capacity: Transitions, rounded down to whole env steps. device: Where they are kept.
        generator: Where the sampling draws from.
    """

    def __init__(self, num_envs: int, capacity: int, *, device: str, generator: torch.Generator | None = None):
        super().__init__(num_envs, capacity, device=device)
        self.generator = generator

    def sample(self, batch_size: int, length: int = 1) -> ReplayBuffer.Batch:
        """``batch_size`` transitions, each of a uniformly drawn stored step and world (rsl_rl's draw for windows of
        one, read from the device-side fill level, so a CUDA graph can capture it)."""
        assert length == 1, "DPG-DDPG samples single transitions"
        if self.num_steps == 0:
            raise RuntimeError("Cannot sample empty replay.")
        num_steps = self._num_steps_tensor
        anchor = (torch.rand(batch_size, device=self.device, generator=self.generator) * num_steps).long()
        env_ids = torch.randint(self.num_envs, (batch_size,), device=self.device, generator=self.generator)
        index = (self._step_tensor - num_steps + anchor) % self.num_slots
        return ReplayBuffer.Batch(
            observations=self.observations[index, env_ids],  # type: ignore[index]
            actions=self.actions[index, env_ids],  # type: ignore[index]
            rewards=self.rewards[index[:, None], env_ids[:, None]],  # type: ignore[index]
            valid=torch.ones(batch_size, 1, dtype=torch.bool, device=self.device),
            next_observations=self.next_observations[index, env_ids],  # type: ignore[index]
            terminated=self.terminated[index, env_ids],  # type: ignore[index]
        )


def make_buffer(num_envs: int, capacity: int, device: str, *, generator: torch.Generator | None = None) -> Replay:
    """The ring buffer, sampling from ``generator``; its tensors are allocated on the first transition."""
    if capacity < num_envs:
        raise ValueError(f"replay capacity ({capacity}) must hold at least one step of each of {num_envs} worlds")
    return Replay(num_envs, capacity, device=device, generator=generator)
