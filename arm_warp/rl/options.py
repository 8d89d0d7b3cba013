"""The command-line options of one training run: ``scripts/train.py``'s, and those of each run of
``scripts/train_population.py``. Every field of ``EnvConfig``, ``TrainConfig`` and its ``AlgorithmConfig`` is an option
(``arm_warp.cli.add_config_options``); an option left out keeps the field's default."""

from __future__ import annotations

import argparse

from ..cli import add_config_options, config_from_options
from ..sim.config import GRIPPER_MODES, REWARD_ARMS, EnvConfig
from ..sim.tasks import TASK_NAMES
from .config import VARIANTS, TrainConfig

ENV = {"skip": ("seed",), "choices": {"task": TASK_NAMES, "arm": REWARD_ARMS, "gripper": GRIPPER_MODES}}
"""The env's options: its seed is the run's (``--seed``, plus the rank under torchrun)."""
TRAIN = {"presets": {"variant": VARIANTS}, "flatten": ("algorithm",)}


def add_run_options(parser: argparse.ArgumentParser, group=None) -> None:
    """A run's own options, its log folder and the checkpoint it resumes (in ``group``, default ``parser``), and
    every config field (in a group of each config)."""
    group = group or parser
    group.add_argument("--log-dir", default=None, help="default: runs/<task>_<variant>_<date-time>")
    group.add_argument("--resume", default=None, help="checkpoint to continue from")
    add_config_options(parser.add_argument_group("the env (EnvConfig)"), EnvConfig, **ENV)
    add_config_options(parser.add_argument_group("the learner (TrainConfig)"), TrainConfig, **TRAIN)


def run_configs(args: argparse.Namespace) -> tuple[EnvConfig, TrainConfig]:
    """The env and learner configs of parsed options, validated.

    Raises:
        ValueError: A setting the run cannot go with (one sentence).
    """
    env_config = config_from_options(args, EnvConfig())
    config = config_from_options(args, TrainConfig(), **TRAIN)
    env_config.validate()
    config.validate()
    return env_config, config
