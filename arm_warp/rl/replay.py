"""Replay of DPG-DDPG: rsl_rl's ring buffer on the training device, holding the raw observation groups compactly.

The learner trains its encoders, so the buffer keeps the sensor readings themselves, not features: for each
transition the groups of s_t, the action, the extrinsic reward, the done and termination flags, and the groups of
s_{t+1} (the final observation where the episode ended). What the learner's own networks set is *not* stored —
the intrinsic reward, the eq. 5 term and the c_vision share of eq. 3's R_perception (the learner stores the env's
reward less that share, ``fresh_vision_reward``) —: they are computed when a batch is sampled, with the current
curiosity model, pose heads and c_vision, so none is stale.

``Replay`` keeps rsl_rl's interface and ring (capacity rounded down to whole env steps, overwriting the oldest) but
stores each observation once: s_{t+1} is read from the next step's s_t, and only the final observations of finished
episodes are kept apart. This file says what goes in and how: depth as float16 (millimetre steps fit exactly up to
2 m; above, to 2 mm), colour as uint8, the rest as float32. ``bytes_per_transition`` gives the memory: for the default
groups (the 80×60 RGB-D view, the asymmetric critic's privileged pose) 26,725.75 bytes — s_t 25,112 (proprio 100,
gripper 8, depth 9,600, colour 14,400, wrench 384, lidar 488, quality 48, confidence 12, privileged pose 28, pose label
28, visibility 8, object 4, its symmetry 4), 1/16 of a final s_{t+1} of 25,068, action 36, reward 4, flags 3 (done,
terminated, valid: a step the watchdog cut short weighs nothing), the serial of its final observation 4 — so 10^6
transitions take 26.7 GB whatever the world count (storing every s_{t+1}, 50.2 GB); with depth alone (``use_rgb``
off), 11,425.75 bytes and 11.4 GB.
"""

from __future__ import annotations

import dataclasses
import math

import torch
from rsl_rl.storage import ReplayBuffer
from tensordict import TensorDict

_STORED_DTYPE = {"depth": torch.float16, "rgb": torch.uint8}
FINALS_SHARE = 1.0 / 16.0
"""Final observations kept per world, as a share of the buffer's steps: enough unless a world's episodes within the
buffer's span last under 16 steps (0.32 s) on average."""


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


def bytes_per_transition(obs: TensorDict, groups, next_groups, action_dim: int) -> float:
    """Memory one stored transition takes in ``Replay``: the groups of s_t, a share ``FINALS_SHARE`` of the groups of
    s_{t+1} (the final observations of finished episodes; the others are the next s_t), the action, the reward, three
    flags (done, terminated, valid) and the serial of its final observation."""
    one = obs[:1]
    size = sum(v.element_size() * v.numel() for v in encode(one, groups).values())
    size += FINALS_SHARE * sum(v.element_size() * v.numel() for v in encode(one, next_groups).values())
    return size + 4 * action_dim + 4 + 3 + 4


@dataclasses.dataclass
class Batch(ReplayBuffer.Batch):
    """rsl_rl's batch of windows, and the first transition's s_{t+1} (what the curiosity model predicts)."""

    following: TensorDict | None
    """s_{t+1} of each window's first transition (``next_observations`` for windows of one); None for longer windows
    unless asked for."""


def concat(first: Batch, second: Batch) -> Batch:
    """One batch of the windows of ``first`` followed by those of ``second`` (of one window length)."""

    def cat(a, b):
        return None if a is None else torch.cat([a, b])

    return Batch(**{f.name: cat(getattr(first, f.name), getattr(second, f.name)) for f in dataclasses.fields(Batch)})


class Replay(ReplayBuffer):
    """A ring buffer of rsl_rl's interface that keeps each observation once, sampling from a run's own ``generator``
    (None: torch's global one), so that runs trained side by side draw their batches as each would alone.

    s_{t+1} of a transition is the next one's s_t unless the episode ended: the observations go to a ring of one slot
    more than the transitions (``observations``: every group of s_t; the newest step's s_{t+1} is held in the slot
    after it until the next step's s_t overwrites it with the same values), and the final observations of finished
    episodes to a ring of ``finals_per_env`` slots per world (``finals``, a share ``FINALS_SHARE`` of the steps).
    A sampled transition whose final observation a later one has overwritten (a world that finished more than
    ``finals_per_env`` episodes within the buffer's span: episodes shorter than 1 / ``FINALS_SHARE`` steps on average)
    comes with ``valid`` false, so that it weighs nothing. A batch is bit for bit what a buffer storing every s_{t+1}
    would return for the same draws.

    Args:
        num_envs: Worlds. capacity: Transitions, rounded down to whole env steps. device: Where they are kept.
        generator: Where the sampling draws from.
    """

    def __init__(self, num_envs: int, capacity: int, *, device: str, generator: torch.Generator | None = None):
        super().__init__(num_envs, capacity, device=device)
        self.generator = generator
        self.finals_per_env = max(2, math.ceil(self.num_slots * FINALS_SHARE))
        """Final observations kept per world."""
        self._count_tensor = torch.zeros((), dtype=torch.long, device=device)
        """Transitions written so far (per world): the global step of the next one."""
        self.finals: TensorDict | None = None
        self.final_count: torch.Tensor | None = None
        """Episodes finished so far, per world."""
        self.final_serial: torch.Tensor | None = None
        """For each stored transition that ended its episode, the serial of its final observation in ``finals``."""

    @torch.no_grad()
    def write_transition(self, transition: ReplayBuffer.Transition) -> None:
        """Copy one transition in at the device-side cursor (device operations only, so that it can be captured)."""
        if self.observations is None:
            self._allocate(transition)
        count, worlds = self._count_tensor, self._worlds
        slot = (count % self.num_slots).view(1)
        here, after = (count % (self.num_slots + 1)).view(1), ((count + 1) % (self.num_slots + 1)).view(1)
        for key, value in transition.observations.items():
            self.observations[key].index_copy_(0, here, value.unsqueeze(0))
        done = transition.dones.bool()
        final = self.final_count % self.finals_per_env  # each world's next slot in the ring of finals
        for key, value in transition.next_observations.items():
            self.observations[key].index_copy_(0, after, value.unsqueeze(0))  # s_{t+1}, until the next s_t
            ring = self.finals[key]
            keep = ring[final, worlds]
            ring[final, worlds] = torch.where(done.view(-1, *[1] * (value.dim() - 1)), value, keep)
        self.final_serial.index_copy_(0, slot, self.final_count.unsqueeze(0))
        self.final_count += done.int()
        self.actions.index_copy_(0, slot, transition.actions.unsqueeze(0))
        self.rewards.index_copy_(0, slot, transition.rewards.unsqueeze(0))
        self.dones.index_copy_(0, slot, done.unsqueeze(0))
        self.terminated.index_copy_(0, slot, transition.terminated.bool().unsqueeze(0))
        count += 1
        self._step_tensor.copy_(count % self.num_slots)
        self._num_steps_tensor.copy_(count.clamp(max=self.num_slots))

    def sample(self, batch_size: int, length: int = 1, *, with_following: bool = False) -> Batch:
        """``batch_size`` windows of up to ``length`` consecutive transitions, each from a uniformly drawn stored step
        and world (rsl_rl's draw and window, read from the device-side fill level, so a CUDA graph can capture it).

        A window stops at the first transition that ended its episode and at the newest stored one; ``valid`` marks
        its transitions, the positions past them repeat its last reward. s_t and the action are the first
        transition's, ``next_observations`` and ``terminated`` the last one's (s_{t+m} for a window of m), and
        ``following`` the first one's s_{t+1} (the same TensorDict for windows of one; for longer windows gathered
        only ``with_following``, None otherwise). A window any of whose
        transitions the watchdog cut short, or whose final observation a later episode overwrote, has the
        ``valid`` observation false.
        """
        if self.num_steps == 0:
            raise RuntimeError("Cannot sample empty replay.")
        num_steps, count = self._num_steps_tensor, self._count_tensor
        anchor = (torch.rand(batch_size, device=self.device, generator=self.generator) * num_steps).long()
        env_ids = torch.randint(self.num_envs, (batch_size,), device=self.device, generator=self.generator)
        first = count - num_steps + anchor  # the global step of each window's first transition
        steps = first.unsqueeze(1) + torch.arange(length, device=self.device)  # (B, length)
        valid = steps < count
        steps = torch.minimum(steps, count - 1)
        worlds = env_ids.unsqueeze(1)
        done = self.dones[steps % self.num_slots, worlds]
        valid[:, 1:] &= torch.cumprod((~done[:, :-1]).long(), dim=1).bool()  # stop after an episode's end
        used = valid.sum(dim=1, keepdim=True)
        steps = steps.gather(1, torch.minimum(torch.arange(length, device=self.device), used - 1))
        observations = self.observations[first % (self.num_slots + 1), env_ids]
        next_observations, intact = self._next(steps[:, -1], env_ids)
        following = next_observations if length == 1 else None
        if length > 1 and with_following:
            following = self._next(first, env_ids)[0]
        if "valid" in observations.keys():
            stable = self.observations["valid"][steps % (self.num_slots + 1), worlds].all(dim=1)
            observations["valid"] = stable & intact
        return Batch(
            observations=observations,
            actions=self.actions[first % self.num_slots, env_ids],
            rewards=self.rewards[steps % self.num_slots, worlds],
            valid=valid,
            next_observations=next_observations,
            terminated=self.terminated[steps[:, -1] % self.num_slots, env_ids],
            following=following,
        )

    def _next(self, step: torch.Tensor, env_ids: torch.Tensor) -> tuple[TensorDict, torch.Tensor]:
        """s_{t+1} of the transitions at global ``step`` of worlds ``env_ids`` (B,): the next s_t, or the final
        observation where the episode ended; and whether that final observation is still held (B,) bool."""
        slot = step % self.num_slots
        done = self.dones[slot, env_ids]
        serial = self.final_serial[slot, env_ids]
        finals = self.finals[serial % self.finals_per_env, env_ids]
        following = self.observations[(step + 1) % (self.num_slots + 1), env_ids]
        out = TensorDict(
            {
                key: torch.where(done.view(-1, *[1] * (value.dim() - 1)), finals[key], following[key])
                for key, value in finals.items()
            },
            batch_size=[len(step)],
            device=self.device,
        )
        return out, ~done | (self.final_count[env_ids] <= serial + self.finals_per_env)

    def clear(self) -> None:
        super().clear()
        self._count_tensor.zero_()
        if self.final_count is not None:
            self.final_count.zero_()

    def _allocate(self, transition: ReplayBuffer.Transition) -> None:
        """The rings, shaped after the first transition (allocated outside any inference mode, as rsl_rl's)."""
        slots, envs, device = self.num_slots, self.num_envs, self.device

        def ring(values: TensorDict, length: int) -> TensorDict:
            return TensorDict(
                {k: torch.empty(length, *v.shape, dtype=v.dtype, device=device) for k, v in values.items()},
                batch_size=[length, envs],
                device=device,
            )

        missing = set(transition.next_observations.keys()) - set(transition.observations.keys())
        assert not missing, f"s_{{t+1}} has groups that s_t lacks: {sorted(missing)}"
        with torch.inference_mode(False):
            self.observations = ring(transition.observations, slots + 1)
            self.finals = ring(transition.next_observations, self.finals_per_env)
            # Left uninitialised (as rsl_rl's), so that the pages of a large buffer are only taken as it fills: no
            # slot is read before it is written.
            self.actions = torch.empty(slots, *transition.actions.shape, dtype=transition.actions.dtype, device=device)
            self.rewards = torch.empty(slots, envs, dtype=transition.rewards.dtype, device=device)
            self.dones = torch.empty(slots, envs, dtype=torch.bool, device=device)
            self.terminated = torch.empty(slots, envs, dtype=torch.bool, device=device)
            self.final_serial = torch.empty(slots, envs, dtype=torch.int32, device=device)
            self.final_count = torch.zeros(envs, dtype=torch.int32, device=device)
            self._worlds = torch.arange(envs, device=device)


def make_buffer(num_envs: int, capacity: int, device: str, *, generator: torch.Generator | None = None) -> Replay:
    """The ring buffer, sampling from ``generator``; its tensors are allocated on the first transition."""
    if capacity < num_envs:
        raise ValueError(f"replay capacity ({capacity}) must hold at least one step of each of {num_envs} worlds")
    return Replay(num_envs, capacity, device=device, generator=generator)
