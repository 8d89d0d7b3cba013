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


def make_buffer(num_envs: int, capacity: int, device: str) -> ReplayBuffer:
    """The ring buffer; its tensors are allocated on the first transition."""
    if capacity < num_envs:
        raise ValueError(f"replay capacity ({capacity}) must hold at least one step of each of {num_envs} worlds")
    return ReplayBuffer(num_envs, capacity, device=device)
