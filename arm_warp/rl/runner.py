"""The runner: rsl_rl's loop, logger and multi-GPU set-up, with checkpoints that survive a kill and load safely.

``DpgRunner`` is rsl_rl's ``OffPolicyRunner`` (the on-policy loop — act, step, process, update — which drives an
off-policy algorithm as well) with four overrides: ``learn`` staggers the worlds' first episodes by default, drawn
from the learner's own generator; ``_configure_multi_gpu`` joins CPU ranks over gloo (rsl_rl's only knows NCCL on
CUDA); ``save`` writes to a temporary file and renames it into place, so a run killed mid-write leaves the previous
checkpoint intact; ``load`` reads with ``torch.load(..., weights_only=True)``, so a checkpoint from elsewhere cannot
run code, and answers a missing, truncated or foreign file with one ``CheckpointError`` sentence.
"""

from __future__ import annotations

import os

import torch
from rsl_rl.runners import OffPolicyRunner


class CheckpointError(Exception):
    """A checkpoint that cannot be resumed from."""


def read_checkpoint(path: str, map_location: str | None = None) -> dict:
    """A checkpoint's contents, read without running code from it; one ``CheckpointError`` sentence if it cannot be."""
    if not os.path.isfile(path):
        raise CheckpointError(f"there is no checkpoint file at {path}")
    try:
        loaded = torch.load(path, weights_only=True, map_location=map_location)
    except Exception as exc:  # a truncated file, a pickle of arbitrary objects, not a torch file at all
        raise CheckpointError(f"{path} is not a readable arm_warp checkpoint ({type(exc).__name__})") from None
    if not isinstance(loaded, dict) or "policy_state_dict" not in loaded or "iter" not in loaded:
        raise CheckpointError(f"{path} is not an arm_warp DPG-DDPG checkpoint")
    return loaded


def read_run_checkpoint(path: str, map_location: str | None = None) -> dict:
    """``read_checkpoint``, of a checkpoint that describes its run (``run``, ``train_config``: what ``evaluate.py``
    rebuilds the env and the learner from); one ``CheckpointError`` sentence if it does not."""
    loaded = read_checkpoint(path, map_location)
    if not loaded.get("run") or "train_config" not in loaded:
        raise CheckpointError(f"{path} holds no run description; it was written before evaluate.py existed")
    return loaded


class DpgRunner(OffPolicyRunner):
    """rsl_rl's runner with safe checkpoints (module docstring); under ``torchrun`` on the CPU it joins the ranks
    over gloo, on CUDA over NCCL on the GPU of its local rank, as rsl_rl does."""

    run_info: dict | None = None
    """Plain values saved with every checkpoint as ``run`` (``train.py``: the task, worlds, seed and env config),
    so that ``evaluate.py`` rebuilds the run's env from the checkpoint alone."""

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = True) -> None:
        """rsl_rl's loop, with the worlds started at random steps into their first episode by default: their resets
        then spread over the episode, and every replay sample mixes all of its phases instead of one at a time."""
        if init_at_random_ep_len:
            self.randomize_episode_starts()
        super().learn(num_learning_iterations, init_at_random_ep_len=False)

    def randomize_episode_starts(self) -> None:
        """rsl_rl's ``init_at_random_ep_len``, drawn from the learner's own generator: every world's steps into its
        episode uniform in [0, max_episode_length)."""
        steps = self.env.episode_length_buf
        high = int(self.env.max_episode_length)
        generator = self.alg.generator
        self.env.episode_length_buf = torch.randint(
            high, steps.shape, generator=generator, device=generator.device, dtype=steps.dtype
        )

    def _configure_multi_gpu(self) -> None:
        if torch.device(self.device).type == "cuda":
            return super()._configure_multi_gpu()
        self.gpu_world_size = int(os.getenv("WORLD_SIZE", "1"))
        self.is_distributed = self.gpu_world_size > 1
        self.gpu_local_rank = int(os.getenv("LOCAL_RANK", "0")) if self.is_distributed else 0
        self.gpu_global_rank = int(os.getenv("RANK", "0")) if self.is_distributed else 0
        if not self.is_distributed:
            self.cfg["multi_gpu"] = None
            return
        self.cfg["multi_gpu"] = {
            "global_rank": self.gpu_global_rank,
            "local_rank": self.gpu_local_rank,
            "world_size": self.gpu_world_size,
        }
        if not torch.distributed.is_initialized():
            torch.distributed.init_process_group(
                backend="gloo", rank=self.gpu_global_rank, world_size=self.gpu_world_size
            )

    def save(self, path: str, infos: dict | None = None) -> None:
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        saved["infos"] = infos
        saved["run"] = self.run_info
        partial = f"{path}.partial"
        torch.save(saved, partial)
        os.replace(partial, path)
        self.logger.save_model(path, self.current_learning_iteration)  # type: ignore[arg-type]

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True, map_location: str | None = None):
        loaded = read_checkpoint(path, map_location or self.device)
        try:
            resume_iteration = self.alg.load(loaded, load_cfg, strict)
        except (KeyError, RuntimeError, ValueError) as exc:
            raise CheckpointError(f"{path} does not match this run's configuration: {exc}") from None
        if resume_iteration:
            self.current_learning_iteration = loaded["iter"]
        return loaded["infos"]
