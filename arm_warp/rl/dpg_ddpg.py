"""DPG-DDPG: the algorithm box of §2.5 of the method, honouring rsl_rl's algorithm contract.

DDPG (Lillicrap et al. 2015) — deterministic actor, Q critic, target networks with Polyak averaging, replay,
exploration noise — on the state of eq. 1 built by the perception of §2.2–2.4, with:

* the reward ``r = r_ext + λ Σ_i α_i c_i R_modality,i + λ_t R_int``: r_ext from the env (eq. 3, whose
  R_perception reads the confidences, c_vision written by this learner into the env's ``vision_confidence`` input
  at every action); the eq. 5 term with R_modality,i the accuracy of modality i's pose head; the curiosity bonus of
  eqs. 10–13. The last two, and r_ext's c_vision share (``fresh_vision_reward``), are computed when a batch is
  sampled, with the current heads, forward model and c_vision;
* an asymmetric critic (``asymmetric_critic``, on by default): Q also reads the true target pose, which only the
  simulator knows; the actor, and so the exported policy, reads the state of eq. 1 alone — unless
  ``privileged_actor``, a diagnostic: it reads the true pose as well, the ceiling of what perception could give;
* exploration: per-world Ornstein–Uhlenbeck noise, each world's std drawn at every episode start
  (``models.ExplorationNoise``);
* losses: the critic's TD error, the actor's −Q (every ``policy_delay`` critic steps), the perception's pose,
  contrastive (eq. 8) and confidence losses (added to the critic's step: the encoders learn from the critic and the
  auxiliary losses — from the auxiliary losses alone without ``perception_from_td`` — the actor reads a detached
  state), and the forward model's MSE (eq. 12), each with Adam;
* options of the learner's core, off by default (``AlgorithmConfig``): n-step returns, clipped double-Q, a
  categorical critic, target policy smoothing, targets after every critic step, a perception clip of its own, symlog
  force inputs, encoders trained by their own losses alone.

rsl_rl's runner drives it (``construct_algorithm``, ``act``, ``process_env_step``, ``compute_returns``, ``update``,
``save``, ``load``, ``get_policy``, ``train_mode``, ``eval_mode``, ``learning_rate``): rollouts run under
``torch.inference_mode()``, so every gradient step and every normaliser update happens in ``update``; on a GPU, with
``cuda_graph``, the gradient steps of an iteration replay as one captured CUDA graph (``_run_updates``).
"""

from __future__ import annotations

import copy
import dataclasses
import functools

import torch
from rsl_rl.utils import CudaGraphCallable, reduce_gradients_in_buckets
from tensordict import TensorDict
from torch import nn

from ..sim.observations import PROPRIO
from . import replay
from .config import AlgorithmConfig, TrainConfig, from_dict, observation_groups
from .curiosity import ForwardCuriosity
from .models import GAINS, TORQUES, Actor, Critic, ExplorationNoise, project_distribution, soft_update
from .perception import Perception, orientation_error_deg, visible

PRIVILEGED_FEATURES = 10
"""What the asymmetric critic (and a privileged actor) reads beyond the state: the target's world pose (7) and its
offset from the TCP (3); with ``privileged_alignment``, ``ALIGNMENT_FEATURES`` more."""
ALIGNMENT_FEATURES = 2
"""The env's ``alignment`` group: the fingers' turn to the target's narrow side (cos kΔ, sin kΔ)."""
TCP_POSITION = PROPRIO["tcp_pos"]
"""The TCP position in the ``proprio`` group [m]."""
GRADIENT_BUCKET_MB = 64.0
"""Largest packed buffer of one gradient all-reduce [MB]."""


def privileged_features(obs: TensorDict, alignment: bool = False) -> torch.Tensor:
    """The target's true world pose and its offset from the TCP (``PRIVILEGED_FEATURES``), and with ``alignment`` the
    fingers' turn to its narrow side (``ALIGNMENT_FEATURES``), from the simulator."""
    target = obs["privileged"]
    parts = [target, target[:, :3] - obs["proprio"][:, TCP_POSITION]]
    return torch.cat(parts + ([obs["alignment"]] if alignment else []), dim=-1)


def privileged_width(groups: list[str]) -> int:
    """How many ``privileged_features`` a reader of ``groups`` takes beside the state (0 without ``privileged``)."""
    return ("privileged" in groups) * PRIVILEGED_FEATURES + ("alignment" in groups) * ALIGNMENT_FEATURES


def n_step_return(
    rewards: torch.Tensor, valid: torch.Tensor, terminated: torch.Tensor, gamma: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The n-step parts of a TD target from the replay's windows (rewards and valid (B, n), terminated (B,)): the
    discounted sum of the window's stored rewards ``Σ_{k<m} γ^k r_{t+k}`` over its m valid transitions, the weight
    ``Σ_{k<m} γ^k`` of a reward term held over the window (those the learner computes at sampling time from s_t —
    eq. 5's term and the curiosity bonus — enter at their value of step t), and the discount of the bootstrap,
    ``γ^m`` (0 where the window's last transition terminated its episode)."""
    powers = gamma ** torch.arange(rewards.shape[1], device=rewards.device, dtype=rewards.dtype)
    weights = powers * valid
    m = valid.sum(dim=1)
    discount = gamma ** m.to(rewards.dtype) * (~terminated.bool()).to(rewards.dtype)
    return (rewards * weights).sum(dim=1), weights.sum(dim=1), discount


ACTOR_STEP_TERMS = ("actor", "behaviour_cloning", "Policy/q_filter_share")
"""The figures of the actor's steps only (every ``policy_delay``-th gradient step), averaged over those."""


def behaviour_cloning_loss(
    policy_actions: torch.Tensor,
    demo_actions: torch.Tensor,
    q_demo: torch.Tensor,
    q_policy: torch.Tensor,
    weight: torch.Tensor,
    *,
    filtered: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Nair et al. (2018)'s Q-filtered behaviour cloning on demonstrated samples: the mean over the samples of
    ``weight`` (B,) — 1 for a valid demonstration, 0 otherwise — of ``‖π(s) − a‖²`` over the torques and the gripper
    command (not the gains: the demonstrator holds them at 1/3, it does not choose them), counted only where the
    critic rates the demonstrated action above the policy's (``q_demo > q_policy``), or everywhere unless
    ``filtered``; and the share of the weighted samples that pass that filter (either way)."""
    squared = (policy_actions - demo_actions).pow(2)  # slices, not a mask: a mask's nonzero syncs with the host
    error = squared[:, :TORQUES].sum(dim=1) + squared[:, TORQUES + GAINS :].sum(dim=1)
    passed = weight * (q_demo > q_policy).to(weight.dtype)
    count = weight.sum().clamp(min=1.0)
    return ((passed if filtered else weight) * error).sum() / count, passed.sum() / count


class Policy(nn.Module):
    """Observations → deterministic action: the perception, the state of eq. 1, the actor (which, when its inputs
    include the ``privileged`` group, also reads ``privileged_features``, with ``alignment`` where they include it)."""

    def __init__(self, perception: Perception, actor: Actor, input_names: list[str], example: TensorDict):
        super().__init__()
        self.perception = perception
        self.actor = actor
        self.input_names = list(input_names)
        """The observation groups the policy reads (rsl_rl's ``obs_groups["actor"]``), in the order of the exported
        module's arguments."""
        self.use_rgb = "rgb" in input_names
        self.confidences = "confidence" in input_names
        self.privileged = "privileged" in input_names
        self.alignment = "alignment" in input_names
        self._example = {g: example[g][:1].detach().cpu().clone() for g in self.input_names}

    def encode(self, obs: TensorDict) -> tuple[torch.Tensor, dict]:
        """The state s_t (eq. 1) and the perception's outputs for a batch of observations."""
        image = obs["depth"] if not self.use_rgb else torch.cat([obs["depth"], obs["rgb"]], dim=1)
        gains = obs["gains"] if "gains" in self.input_names else None
        out = self.perception(image, obs["wrench"], obs["lidar"], obs["quality"], gains)
        parts = [obs["proprio"], obs["gripper"]]
        if self.confidences:
            c = torch.cat([out["c_vision"].unsqueeze(-1), obs["confidence"][:, 1:]], dim=-1)
            parts.append(c)
        parts.append(out["fused"])
        return torch.cat(parts, dim=-1), out

    def actor_input(self, state: torch.Tensor, obs: TensorDict) -> torch.Tensor:
        """What the actor reads: the state, and for a privileged actor the target's true pose too."""
        if not self.privileged:
            return state
        return torch.cat([state, privileged_features(obs, self.alignment)], dim=-1)

    def act(self, obs: TensorDict) -> tuple[torch.Tensor, dict]:
        """The deterministic action and the perception's outputs."""
        state, out = self.encode(obs)
        return self.actor(self.actor_input(state, obs)), out

    def forward(self, obs: TensorDict) -> torch.Tensor:
        return self.act(obs)[0]

    def as_jit(self) -> torch.jit.ScriptModule:
        """TorchScript of the policy for rsl_rl's ``export_policy_to_jit``, traced (a ``TensorDict`` argument cannot
        be scripted): the groups of ``input_names`` as positional tensors → actions. Run on the CPU."""
        exported = _Exported(self)
        return torch.jit.trace(exported, exported.get_dummy_inputs())

    def as_onnx(self) -> nn.Module:
        """The same module for rsl_rl's ``export_policy_to_onnx`` (``get_dummy_inputs``, input and output names)."""
        return _Exported(self)


class _Exported(nn.Module):
    """A CPU copy of a ``Policy`` that takes its observation groups as positional tensors."""

    def __init__(self, policy: Policy):
        super().__init__()
        self.policy = copy.deepcopy(policy).cpu().eval()
        self.input_names = list(policy.input_names)
        self.output_names = ["actions"]

    def forward(self, *groups: torch.Tensor) -> torch.Tensor:
        return self.policy(dict(zip(self.input_names, groups, strict=True)))

    def get_dummy_inputs(self) -> tuple[torch.Tensor, ...]:
        return tuple(self.policy._example[g] for g in self.input_names)


class _CapturedUpdates(CudaGraphCallable):
    """rsl_rl's captured graph with the learner's own generator registered beside the default one, so that every
    replay of the graph advances it (and samples new transitions) instead of repeating the captured draws."""

    def __init__(self, fn, device: str, generator: torch.Generator):
        super().__init__(fn, device)
        self.generator = generator

    def __call__(self, *args: torch.Tensor | TensorDict) -> dict[str, torch.Tensor]:
        if self.graph is None and self.num_calls >= self.num_warmup:
            with torch.cuda.device(self._stream.device):
                self._static_args = tuple(arg.clone() for arg in args)
                graph = torch.cuda.CUDAGraph()
                with torch.inference_mode(False):
                    graph.register_generator_state(torch.cuda.default_generators[self._stream.device.index])
                    graph.register_generator_state(self.generator)
                with torch.cuda.graph(graph, stream=self._stream):
                    self._static_outputs = self.fn(*self._static_args)
                self.graph = graph
        return super().__call__(*args)  # a captured graph replays


class DpgDdpg:
    """The learner (see the module docstring).

    Args:
        obs: One observation of the env (shapes and groups).
        num_envs: Worlds.
        action_dim: 9, or 10 with a gripper command.
        config: The run's configuration (variant and algorithm).
        device: Training device.
        multi_gpu_cfg: rsl_rl's multi-GPU settings under ``torchrun`` (the world size), or None.
        obs_groups: rsl_rl's observation sets: ``actor``, ``critic`` and ``perception`` (the labels); default
            ``config.observation_groups(config)``.
        vision_confidence: The env's input of c_vision, ``(num_envs,)``, which ``act`` writes (eq. 3's R_perception
            reads it in the next step); None for an env that has none.
        vision_reward_weight: What the env's reward pays per unit of that c_vision (ω1 · 0.5 under eq. 3), which
            ``fresh_vision_reward`` takes out of the stored rewards and pays at sampling time.
    """

    def __init__(
        self,
        obs: TensorDict,
        num_envs: int,
        action_dim: int,
        config: TrainConfig,
        device: str,
        multi_gpu_cfg: dict | None = None,
        obs_groups: dict[str, list[str]] | None = None,
        vision_confidence: torch.Tensor | None = None,
        vision_reward_weight: float = 0.0,
    ):
        self.config = config
        self.variant = config.variant
        a: AlgorithmConfig = config.algorithm
        self.cfg = a
        self.device = device
        self.num_envs = num_envs
        self.action_dim = action_dim
        self.multi_gpu_cfg = multi_gpu_cfg
        self.world_size = multi_gpu_cfg["world_size"] if multi_gpu_cfg else 1
        """Processes of a ``torchrun`` launch: each steps its own worlds and samples its own replay; gradients are
        averaged over all of them before every optimiser step, so that the parameters stay identical."""
        groups = obs_groups or observation_groups(config)
        self.obs_groups = {k: list(v) for k, v in groups.items()}
        """rsl_rl's observation sets of this run (``actor``, ``critic``, ``perception``)."""
        missing = sorted({g for names in groups.values() for g in names} - set(obs.keys()))
        if missing:
            raise ValueError(f"the env has no {', '.join(missing)} observation group, which this run reads")
        self.vision_confidence = vision_confidence
        self.vision_reward = vision_reward_weight if a.fresh_vision_reward and vision_confidence is not None else 0.0
        """The reward per unit of c_vision paid at sampling time (0: the stored reward holds all of eq. 3's)."""
        rank = multi_gpu_cfg["global_rank"] if multi_gpu_cfg else 0
        self.seed = config.seed + rank
        """Seed of this learner's parameters and of its ``generator``."""
        self.generator = torch.Generator(device=device)
        """This learner's own random stream: its exploration noise, warm-up actions, replay samples and the random
        starts of its worlds' first episodes draw from it alone, so that runs trained side by side in one process
        (``population.py``) draw exactly as each would alone."""
        self.generator.manual_seed(self.seed)
        # The parameters come from a stream of the seed, forked so that the global one is left as it was.
        with torch.random.fork_rng(devices=[device] if torch.device(device).type == "cuda" else []):
            torch.manual_seed(self.seed)
            self._build_networks(obs, action_dim, groups)
        self.learning_rate = a.critic_learning_rate
        self.groups = list(dict.fromkeys([*groups["actor"], *groups["critic"]]))
        """The groups stored in the replay for s_t and s_{t+1}: what the actor and the critic read."""
        self.label_groups = [g for g in groups["perception"] if g not in self.groups]
        """The groups stored for s_t only: the perception's labels and what eq. 5's term reads."""
        self.noise = ExplorationNoise(
            num_envs,
            action_dim,
            std_min=a.exploration_std_min,
            std_max=a.exploration_std,
            theta=a.noise_theta,
            device=device,
            generator=self.generator,
        )
        self.storage = replay.make_buffer(num_envs, a.buffer_capacity, device, generator=self.generator)
        self.demos: replay.Replay | None = None
        """The demonstrations (``begin_demonstrations``), which every batch draws ``demo_share`` of its windows from;
        None: none recorded."""
        self.transition = replay.ReplayBuffer.Transition()
        self.num_env_steps = 0
        self.num_updates = 0
        self.episodes = torch.zeros((), device=device)
        """Finished episodes of this process's worlds."""
        self.clock = torch.zeros((), device=device)
        """Finished episodes of the worlds of all ranks at the last update: the clock of λ_t (eq. 13)."""
        self.successes = torch.zeros((), device=device)
        """Of those, the successful ones (the training curve of the evaluation reads both)."""
        self.close_turns = torch.zeros(2, device=device)
        """The sum and the count of the env's ``close_turn`` over the episodes that finished since the last update with
        a close near a target that has a narrow side: ``Policy/close_turn_deg``, their mean (NaN where none)."""
        self.use_cuda_graph = a.cuda_graph and torch.device(device).type == "cuda" and self.world_size == 1
        """Replay each iteration's gradient steps as one CUDA graph (``_run_updates``); not under ``torchrun``,
        whose all-reduces between the steps stay eager."""
        self._update_graphs: dict[int, _CapturedUpdates] = {}
        """The captured graphs, one per phase of the actor's delay at an iteration's first step."""
        self._configure_optimizers()

    def _build_networks(self, obs: TensorDict, action_dim: int, groups: dict[str, list[str]]) -> None:
        """The perception, actor, critic, their targets, the curiosity model and their optimisers: every parameter draw
        of the learner."""
        a = self.cfg
        channels = obs["depth"].shape[1] + (3 if a.use_rgb else 0)
        image_shape = (channels, *obs["depth"].shape[2:])
        perception = Perception(
            image_shape,
            obs["wrench"].shape[1:],
            obs["lidar"].shape[1:],
            feature_dim=a.feature_dim,
            attention=self.variant.attention,
            gain_fusion=a.gain_fusion,
            symlog_inputs=a.symlog_inputs,
            flat_readout=a.flat_readout,
        )
        confidences = "confidence" in groups["actor"]
        self.state_dim = obs["proprio"].shape[1] + obs["gripper"].shape[1] + (3 if confidences else 0) + a.feature_dim
        actor_dim = self.state_dim + privileged_width(groups["actor"])
        actor = Actor(
            actor_dim,
            action_dim,
            hidden_dims=a.hidden_dims,
            fixed_gains=not self.variant.dynamic_gains,
            gain_floor=a.gain_floor,
        )
        self.policy = Policy(perception, actor, groups["actor"], obs).to(self.device)
        self.perception, self.actor = self.policy.perception, self.policy.actor
        self.asymmetric = "privileged" in groups["critic"]
        """The critic reads ``privileged_features`` too (the true target pose, which only the simulator knows)."""
        self.critic_alignment = "alignment" in groups["critic"]
        """Whether those include the fingers' turn to the target's narrow side (``privileged_alignment``)."""
        critic_dim = self.state_dim + privileged_width(groups["critic"])
        self.critic = Critic(
            critic_dim,
            action_dim,
            hidden_dims=a.hidden_dims,
            count=a.critics,
            bins=a.critic_bins,
            value_range=a.value_range,
        ).to(self.device)
        self.target_policy = copy.deepcopy(self.policy).requires_grad_(False)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=a.actor_learning_rate)
        self.critic_optimizer = torch.optim.Adam(
            [
                {"params": self.critic.parameters(), "lr": a.critic_learning_rate},
                {"params": self.perception.parameters(), "lr": a.perception_learning_rate},
            ]
        )
        self.curiosity = None
        if self.variant.curiosity:
            self.curiosity = ForwardCuriosity(self.state_dim, action_dim, learning_rate=a.curiosity_learning_rate)
            self.curiosity.to(self.device)

    # --- rsl_rl's algorithm contract -----------------------------------------------------------------------------

    @staticmethod
    def construct_algorithm(obs: TensorDict, env, cfg: dict, device: str) -> DpgDdpg:
        config = from_dict(cfg["algorithm"]["train_config"])
        return DpgDdpg(
            obs,
            env.num_envs,
            env.num_actions,
            config,
            device,
            multi_gpu_cfg=cfg.get("multi_gpu"),
            obs_groups=cfg["obs_groups"],
            vision_confidence=getattr(env, "vision_confidence_torch", None),
            vision_reward_weight=getattr(env, "vision_reward_weight", 0.0),
        )

    @torch.no_grad()
    def act(self, obs: TensorDict, actions: torch.Tensor | None = None) -> torch.Tensor:
        """Exploratory actions (uniform during warm-up), or a demonstrator's ``actions`` to store in their place
        (``demonstrations.record``); writes c_vision into the env's ``vision_confidence`` input."""
        state, out = self.policy.encode(obs)
        if self.vision_confidence is not None:
            self.vision_confidence.copy_(out["c_vision"])
        if actions is None and self.num_env_steps < self.cfg.warmup_steps:
            actions = self.actor.uniform(self.num_envs, self.device, generator=self.generator)
        elif actions is None:
            actions = self.actor.explore(self.policy.actor_input(state, obs), self.noise.sample())
        self.transition.observations = replay.encode(obs, self.groups + self.label_groups)
        self.transition.actions = actions
        return actions

    @torch.no_grad()
    def process_env_step(self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict) -> dict:
        done = self._store(self.storage, obs, rewards, dones, extras)
        self.noise.reset(done)  # a new episode: its world's own std and a fresh noise process
        self.num_env_steps += 1
        self.episodes += done.sum()
        self.successes += (done & extras["success"].reshape(-1).bool()).sum()
        if "close_turn" in extras:
            turn = extras["close_turn"].reshape(-1)
            counted = done & (turn >= 0.0)
            self.close_turns += torch.stack([torch.where(counted, turn, 0.0).sum(), counted.sum().to(turn.dtype)])
        return {"reward": rewards.float()}

    def begin_demonstrations(self, steps: int) -> None:
        """An empty buffer of ``steps`` env steps of every world for the demonstrations (``demo_episodes``)."""
        self.demos = replay.make_buffer(self.num_envs, steps * self.num_envs, self.device, generator=self.generator)

    @torch.no_grad()
    def store_demonstration(
        self, obs: TensorDict, rewards: torch.Tensor, dones: torch.Tensor, extras: dict, valid: torch.Tensor
    ) -> None:
        """``process_env_step`` of a step of the demonstrator that ``act`` was given: into the demonstrations' buffer,
        weighing nothing where not ``valid`` (a world whose demonstrated episode has ended), and not counted among the
        run's env steps and episodes."""
        self._store(self.demos, obs, rewards, dones, extras, valid=valid)

    def _store(self, storage, obs, rewards, dones, extras, *, valid: torch.Tensor | None = None) -> torch.Tensor:
        """The step's transition (``act``'s s_t and action) into ``storage``; returns the done flags."""
        done = dones.reshape(-1).bool()
        time_out = extras["time_outs"].reshape(-1).bool()
        final = extras["final_obs"]
        next_obs = TensorDict(
            {g: torch.where(done.view(-1, *[1] * (obs[g].dim() - 1)), final[g], obs[g]) for g in self.groups},
            batch_size=obs.batch_size,
            device=obs.device,
        )
        self.transition.rewards = rewards.reshape(-1).float()
        if self.vision_reward:  # the share of the c_vision ``act`` wrote: paid when sampled, with the c_vision of then
            self.transition.rewards = self.transition.rewards - self.vision_reward * self.vision_confidence
        # A step the watchdog cut short is stored but weighs nothing in the losses (``valid``).
        unstable = extras["unstable"].reshape(-1).bool() if "unstable" in extras else torch.zeros_like(done)
        self.transition.observations["valid"] = ~unstable if valid is None else ~unstable & valid
        self.transition.next_observations = replay.encode(next_obs, self.groups, copy=False)  # torch.where made it
        self.transition.dones = done
        self.transition.terminated = done & ~time_out
        storage.add_transition(self.transition)
        self.transition.clear()
        return done

    def compute_returns(self, obs: TensorDict) -> None:
        """TD targets are computed per sampled batch in ``update`` (no-op)."""

    def update(self) -> tuple[dict[str, float], dict[str, float]]:
        return self.finish_update(self.launch_update())

    def launch_update(self) -> tuple[dict[str, torch.Tensor], dict[str, int]] | None:
        """The first half of ``update``: launches the iteration's gradient steps (on the current CUDA stream) and
        returns their sums and counts, not yet read back, so that a population launches every run's steps before it
        waits for any (``population.py``); None during the warm-up."""
        if self.num_env_steps < self.cfg.warmup_steps:
            return None
        self.clock.copy_(self.episodes)  # in place: a captured graph reads this tensor
        if self.world_size > 1:  # λ_t runs on the episodes of all ranks, so that every rank weighs R_int alike
            torch.distributed.all_reduce(self.clock)
        phase = self.num_updates % self.cfg.policy_delay
        if self.use_cuda_graph:
            if phase not in self._update_graphs:
                self._update_graphs[phase] = _CapturedUpdates(
                    functools.partial(self._run_updates, phase), self.device, self.generator
                )
            sums = self._update_graphs[phase]()
        else:
            sums = self._run_updates(phase)
        n = self.cfg.updates_per_iteration
        self.num_updates += n
        # The actor's loss comes every policy_delay steps only; λ_t once an iteration.
        actor_steps = sum((phase + i) % self.cfg.policy_delay == 0 for i in range(n))
        counts = {k: actor_steps for k in ACTOR_STEP_TERMS} | {"Curiosity/lambda_t": 1, "Policy/close_turn_deg": 1}
        total, count = self.close_turns.unbind()
        sums = {**sums, "Policy/close_turn_deg": torch.where(count > 0, total / count.clamp(min=1), torch.nan)}
        self.close_turns.zero_()
        return sums, {k: counts.get(k, n) for k in sums}

    @staticmethod
    def finish_update(
        launched: tuple[dict[str, torch.Tensor], dict[str, int]] | None,
    ) -> tuple[dict[str, float], dict[str, float]]:
        """The second half of ``update``: the mean losses and statistics of what ``launch_update`` launched, in one
        read-back for all of them (not one per figure)."""
        if launched is None:
            return {}, {}
        sums, counts = launched
        values = torch.stack([v.float() / counts[k] for k, v in sums.items()]).tolist()
        means = dict(zip(sums, values, strict=True))
        losses = {k: v for k, v in means.items() if k.split("/")[0] not in ("Perception", "Policy", "Curiosity")}
        stats = {k: v for k, v in means.items() if k not in losses}
        return losses, stats

    def _run_updates(self, phase: int) -> dict[str, torch.Tensor]:
        """The gradient steps of one iteration, the first at ``phase`` of the actor's delay; returns the sums of their
        losses and statistics. Every operation, the replay's sampling included, stays on the device, so that on a GPU
        (``cuda_graph``) the whole of it is captured as one CUDA graph (rsl_rl's ``CudaGraphCallable``, as its SAC
        does): one replay an iteration instead of ~950 launches a step, which bound the eager step whatever the batch
        (``docs/performance.md``)."""
        sums: dict[str, torch.Tensor] = {}
        for i in range(self.cfg.updates_per_iteration):
            for key, value in self._update_step(update_actor=(phase + i) % self.cfg.policy_delay == 0).items():
                sums[key] = sums[key] + value.detach() if key in sums else value.detach()
        if self.curiosity is not None:
            sums["Curiosity/lambda_t"] = self.curiosity.weight_at(self.clock)
        return sums

    def _configure_optimizers(self) -> None:
        """Make every optimiser capturable (its step count on the device) for a CUDA graph, or not; a loaded
        optimiser state takes the setting of this run, not of the run that saved it. Drops graphs already captured:
        they hold the addresses of the old state."""
        for optimizer in self._optimizers():
            for group in optimizer.param_groups:
                group["capturable"] = self.use_cuda_graph
            for state in optimizer.state.values():
                if "step" in state:
                    state["step"] = state["step"].to(self.device if self.use_cuda_graph else "cpu", torch.float32)
        self._update_graphs.clear()

    def _optimizers(self) -> list[torch.optim.Optimizer]:
        curiosity = [self.curiosity.optimizer] if self.curiosity is not None else []
        return [self.actor_optimizer, self.critic_optimizer, *curiosity]

    def train_mode(self) -> None:
        for m in (self.policy, self.critic):
            m.train()

    def eval_mode(self) -> None:
        for m in (self.policy, self.critic):
            m.eval()

    def get_policy(self) -> Policy:
        return self.policy

    def compile(self, mode: str | None = None) -> None:
        """``torch.compile`` is not used: on a GPU the iteration's updates can be one CUDA graph (``cuda_graph``)."""

    def broadcast_parameters(self) -> None:
        for module in self._modules():
            for tensor in module.state_dict().values():
                torch.distributed.broadcast(tensor, src=0)

    def save(self) -> dict:
        """Only tensors and plain values, so that ``torch.load(..., weights_only=True)`` reads it."""
        out = {f"{name}_state_dict": m.state_dict() for name, m in self._named_modules()}
        out["actor_optimizer_state_dict"] = self.actor_optimizer.state_dict()
        out["critic_optimizer_state_dict"] = self.critic_optimizer.state_dict()
        if self.curiosity is not None:
            out["curiosity_optimizer_state_dict"] = self.curiosity.optimizer.state_dict()
        out["num_env_steps"] = self.num_env_steps
        out["num_updates"] = self.num_updates
        out["episodes"] = float(self.episodes)
        out["successes"] = float(self.successes)
        out["generator_state"] = self.generator.get_state()
        out["variant"] = self.variant.name
        out["train_config"] = dataclasses.asdict(self.config)
        return out

    def load(self, loaded: dict, load_cfg: dict | None, strict: bool) -> bool:
        if loaded.get("variant") != self.variant.name:
            raise ValueError(f"the checkpoint is of variant {loaded.get('variant')!r}, not {self.variant.name!r}")
        saved = from_dict(loaded["train_config"]).algorithm
        checks = (
            ("critic", self.asymmetric, saved.asymmetric_critic, ("a plain", "an asymmetric")),
            ("actor", self.cfg.privileged_actor, saved.privileged_actor, ("a plain", "a privileged")),
            (
                "privileged input",
                self.cfg.privileged_alignment,
                saved.privileged_alignment,
                ("a pose-only", "a pose-and-alignment"),
            ),
        )
        for part, ours, theirs, kinds in checks:
            if ours != theirs:
                raise ValueError(f"the checkpoint has {kinds[theirs]} {part}, this run {kinds[ours]} one")
        for name, m in self._named_modules():
            m.load_state_dict(loaded[f"{name}_state_dict"], strict=strict)
        _load_optimizer(self.actor_optimizer, loaded["actor_optimizer_state_dict"])
        _load_optimizer(self.critic_optimizer, loaded["critic_optimizer_state_dict"])
        if self.curiosity is not None:
            _load_optimizer(self.curiosity.optimizer, loaded["curiosity_optimizer_state_dict"])
        self.num_env_steps = int(loaded["num_env_steps"])
        self.num_updates = int(loaded["num_updates"])
        self.episodes.fill_(float(loaded["episodes"]))
        self.successes.fill_(float(loaded.get("successes", 0.0)))
        state = loaded.get("generator_state")
        # the run's stream goes on where it stopped instead of drawing its start again, on a device of the kind it
        # was saved on (a CUDA generator's state does not fit a CPU one's: a GPU run's checkpoint evaluated or resumed
        # on a CPU keeps this run's own stream)
        if state is not None and state.numel() == self.generator.get_state().numel():
            self.generator.set_state(state.cpu())
        self._configure_optimizers()
        return True

    # --- the update ----------------------------------------------------------------------------------------------

    def _named_modules(self):
        modules = [
            ("policy", self.policy),
            ("critic", self.critic),
            ("target_policy", self.target_policy),
            ("target_critic", self.target_critic),
        ]
        if self.curiosity is not None:
            modules.append(("curiosity", self.curiosity))
        return modules

    def _modules(self):
        return [m for _, m in self._named_modules()]

    def _reduce_gradients(self, params) -> None:
        """Average the gradients of ``params`` over the ranks (rsl_rl's bucketed all-reduce, as its PPO does)."""
        if self.world_size > 1:
            reduce_gradients_in_buckets(params, self.world_size, GRADIENT_BUCKET_MB)

    def _critic_input(self, state: torch.Tensor, obs: TensorDict) -> torch.Tensor:
        """The state, and for an asymmetric critic the target's privileged pose and its offset from the TCP."""
        if not self.asymmetric:
            return state
        return torch.cat([state, privileged_features(obs, self.critic_alignment)], dim=-1)

    def _update_step(self, update_actor: bool) -> dict[str, torch.Tensor]:
        a, v = self.cfg, self.variant
        # s_{t+1} apart from s_{t+m} only for the curiosity model, which predicts it
        with_following = self.curiosity is not None
        demos = round(a.demo_share * a.batch_size) if self.demos is not None else 0
        batch = self.storage.sample(a.batch_size - demos, a.return_steps, with_following=with_following)
        if demos:  # a share of the windows from the demonstrations
            batch = replay.concat(batch, self.demos.sample(demos, a.return_steps, with_following=with_following))
        obs, next_obs = replay.decode(batch.observations), replay.decode(batch.next_observations)
        following = next_obs if batch.following is None or a.return_steps == 1 else replay.decode(batch.following)
        actions = batch.actions
        target = obs["target_camera"][:, :3]
        state, out = self.policy.encode(obs)
        with torch.no_grad():
            next_state, _ = self.target_policy.encode(next_obs)
            reward, held, discount = n_step_return(batch.rewards, batch.valid, batch.terminated, a.gamma)
            # eq. 3's c_vision share with the online c_vision of s_t (held over a window as eq. 5's term is)
            vision_share = self.vision_reward * out["c_vision"]
            reward = reward + held * vision_share
            terms = {"Policy/reward_extrinsic": (batch.rewards[:, 0] + vision_share).mean()}
            c = torch.cat([out["c_vision"].unsqueeze(-1), obs["confidence"][:, 1:]], dim=-1)
            gains = actions[:, TORQUES : TORQUES + GAINS]  # 1/3 each where the policy does not choose them
            modality = (gains * c * Perception.modality_rewards(out, target)).sum(-1)
            reward = reward + held * a.w_modality * modality
            terms["Policy/reward_modality"] = a.w_modality * modality.mean()
            if self.curiosity is not None:
                # f_φ predicts s_{t+1} in the space of the s_t it reads: both from the online encoders.
                curiosity_next, _ = self.policy.encode(following)
                bonus = self.curiosity.weight_at(self.clock) * self.curiosity.intrinsic(state, actions, curiosity_next)
                reward = reward + held * bonus
                terms["Policy/reward_intrinsic"] = bonus.mean()
            target_input = self.target_policy.actor_input(next_state, next_obs)
            if a.target_noise > 0.0:  # target policy smoothing: clipped noise on the target action
                noise = torch.randn(actions.shape, device=actions.device, generator=self.generator)
                noise = (a.target_noise * noise).clamp(-a.target_noise_clip, a.target_noise_clip)
                next_action = self.target_policy.actor.explore(target_input, noise)
            else:
                next_action = self.target_policy.actor(target_input)
            next_out = self.target_critic.outputs(self._critic_input(next_state, next_obs), next_action)
            if self.critic.bins:  # the distribution of the head of the lowest Q, shifted and projected
                lowest = self.target_critic.values(next_out).argmin(dim=0)
                probs = torch.softmax(next_out, dim=-1)
                probs = probs.gather(0, lowest.view(1, -1, 1).expand(1, -1, probs.shape[-1]))[0]
                y = project_distribution(probs, reward, discount, self.critic.support)
            else:
                y = reward + discount * next_out.squeeze(-1).amin(dim=0)
        critic_state = self._critic_input(state if a.perception_from_td else state.detach(), obs)
        valid = obs["valid"].float()
        out_q = self.critic.outputs(critic_state, actions)
        if self.critic.bins:  # cross-entropy against the projected target, the mean over the heads
            td = -(y * torch.log_softmax(out_q, dim=-1)).sum(dim=-1).mean(dim=0)
        else:
            td = (out_q.squeeze(-1) - y).pow(2).mean(dim=0)
        critic_loss = (td * valid).sum() / valid.sum().clamp(min=1.0)
        # The pose losses count the samples whose target the camera could see (of the valid ones).
        seen_mask = visible(obs["visibility"]) & (valid > 0)
        p = self.perception.losses(
            out,
            target,
            obs["object_id"],
            seen_mask,
            target_orientation=obs["target_camera"][:, 3:7],
            symmetry=obs["object_symmetry"],
        )
        perception_loss = (
            a.w_pose * (p["pose"] + p["pose_modality"])
            + a.w_orientation * p["orientation"]
            + a.w_confidence * p["confidence"]
        )
        if v.contrastive:
            perception_loss = perception_loss + a.w_contrastive * p["contrastive"]
        self.critic_optimizer.zero_grad(set_to_none=True)
        (critic_loss + perception_loss).backward()
        critic_params, perception_params = list(self.critic.parameters()), list(self.perception.parameters())
        self._reduce_gradients([*critic_params, *perception_params])
        norms = [
            nn.utils.get_total_norm([p.grad for p in params if p.grad is not None])
            for params in (critic_params, perception_params)
        ]
        if a.perception_max_grad_norm is None:
            nn.utils.clip_grads_with_norm_(
                [*critic_params, *perception_params], a.max_grad_norm, torch.stack(norms).norm()
            )
        else:
            nn.utils.clip_grads_with_norm_(critic_params, a.max_grad_norm, norms[0])
            nn.utils.clip_grads_with_norm_(perception_params, a.perception_max_grad_norm, norms[1])
        self.critic_optimizer.step()
        if a.target_every_step:
            self._update_targets()

        losses = {
            "critic": critic_loss,
            "pose": p["pose"],
            "pose_modality": p["pose_modality"],
            "orientation": p["orientation"],
            "contrastive": p["contrastive"],
            "confidence": p["confidence"],
        }
        if update_actor:
            s = state.detach()
            policy_actions = self.actor(self.policy.actor_input(s, obs))
            q_policy = self.critic.lowest(critic_state.detach(), policy_actions)
            actor_loss = -q_policy.mean()
            if demos and a.demo_bc_weight > 0.0:  # the last rows of the batch are the demonstrations'
                with torch.no_grad():
                    q_demo = self.critic.lowest(critic_state.detach(), actions)
                    weight = valid * (torch.arange(len(valid), device=valid.device) >= len(valid) - demos)
                bc, passed = behaviour_cloning_loss(
                    policy_actions, actions, q_demo, q_policy.detach(), weight, filtered=a.demo_bc_filter
                )
                actor_loss = actor_loss + a.demo_bc_weight * bc
                losses["behaviour_cloning"], losses["Policy/q_filter_share"] = bc, passed
            self.actor_optimizer.zero_grad(set_to_none=True)
            actor_loss.backward()
            self._reduce_gradients(self.actor.parameters())
            nn.utils.clip_grad_norm_(self.actor.parameters(), a.max_grad_norm)
            self.actor_optimizer.step()
            losses["actor"] = actor_loss
            if not a.target_every_step:
                self._update_targets()
        if self.curiosity is not None:
            reduce = self._reduce_gradients if self.world_size > 1 else None
            losses["curiosity"] = self.curiosity.update(state.detach(), actions, curiosity_next, reduce, weight=valid)
        with torch.no_grad():
            error_mm = 1000.0 * (out["pose"] - target).norm(dim=-1)
            seen = seen_mask.float()
            stats = {
                "Perception/pose_rmse_mm": error_mm.pow(2).mean().sqrt(),
                # Over the samples the pose losses count: what the encoder can be asked to see.
                "Perception/pose_rmse_in_view_mm": ((error_mm.pow(2) * seen).sum() / seen.sum().clamp(min=1)).sqrt(),
                "Perception/orientation_error_in_view_deg": (
                    orientation_error_deg(out["orientation"], obs["target_camera"][:, 3:7], obs["object_symmetry"])
                    * seen
                ).sum()
                / seen.sum().clamp(min=1),
                "Perception/target_in_view": seen.mean(),
                "Perception/c_vision": out["c_vision"].mean(),
                **{f"Perception/beta_{m}": out["weights"][:, i].mean() for i, m in enumerate(("v", "f", "l"))},
                **{f"Policy/alpha_{m}": actions[:, TORQUES + i].mean() for i, m in enumerate(("v", "f", "l"))},
                "Policy/q": self.critic.values(out_q).mean(),
                "Policy/critic_grad_norm": norms[0],
                "Perception/encoder_grad_norm": norms[1],
                **terms,
            }
        return {**losses, **stats}

    def _update_targets(self) -> None:
        """Polyak averaging of the target perception, actor and critic toward the online ones."""
        soft_update(self.target_policy, self.policy, self.cfg.tau)
        soft_update(self.target_critic, self.critic, self.cfg.tau)


def _load_optimizer(optimizer: torch.optim.Optimizer, state: dict) -> None:
    """Adam's moments and step counts from ``state``, this run's learning rates: ``load_state_dict`` would restore the
    saved run's, so that a resume with other rates went on with the old ones."""
    rates = [group["lr"] for group in optimizer.param_groups]
    optimizer.load_state_dict(state)
    for group, rate in zip(optimizer.param_groups, rates, strict=True):
        group["lr"] = rate
