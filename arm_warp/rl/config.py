"""Configuration of the learner: frozen dataclasses with units in their docstrings, the five ablation variants of §2.6
as instances, and the one conversion to rsl_rl's runner dict."""

from __future__ import annotations

import dataclasses

VARIANT_NAMES = ("dpg_ddpg", "no_dpg", "no_attn", "no_im", "standard_ddpg")


@dataclasses.dataclass(frozen=True, kw_only=True)
class Variant:
    """Which of the method's modules are on (§2.6). Everything else is the same in every variant: the encoders, the
    pose and c_vision losses that train them, the asymmetric critic, the reward of eq. 3 (R_perception included) and
    eq. 5's term λ Σ α_i c_i R_modality,i (with α = 1/3 where the policy does not choose it); ``docs/study.md`` has
    the table."""

    name: str
    dynamic_gains: bool = True
    """The policy chooses the gains α (eq. 2); off: α = 1/3 (``no_dpg``)."""
    attention: bool = True
    """SNR-aware attention fusion (eqs. 6, 7, 9); off: the features are concatenated (``no_attn``)."""
    curiosity: bool = True
    """The intrinsic reward of eqs. 10–13; off: extrinsic reward only (``no_im``)."""
    confidence_state: bool = True
    """The confidences c_vision, c_force, c_lidar in the state (eq. 1)."""
    contrastive: bool = True
    """The cross-modal contrastive loss of the fusion module (eq. 8)."""


VARIANTS = {
    "dpg_ddpg": Variant(name="dpg_ddpg"),
    "no_dpg": Variant(name="no_dpg", dynamic_gains=False),
    "no_attn": Variant(name="no_attn", attention=False),
    "no_im": Variant(name="no_im", curiosity=False),
    "standard_ddpg": Variant(
        name="standard_ddpg",
        dynamic_gains=False,
        attention=False,
        curiosity=False,
        confidence_state=False,
        contrastive=False,
    ),
}
"""The ablation arms of §2.6: the full method and the four that lack one module or (``standard_ddpg``) all of them."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class AlgorithmConfig:
    """DPG-DDPG (the algorithm box of §2.5) and its losses."""

    gamma: float = 0.99
    """Discount [-]."""
    tau: float = 0.005
    """Soft-update rate of the target networks [-]."""
    actor_learning_rate: float = 1e-4
    critic_learning_rate: float = 1e-3
    perception_learning_rate: float = 3e-4
    curiosity_learning_rate: float = 1e-3
    batch_size: int = 256
    """Transitions per gradient step."""
    updates_per_iteration: int = 16
    """Gradient steps after each collection of ``steps_per_iteration`` env steps of every world."""
    policy_delay: int = 2
    """Critic steps per actor step."""
    buffer_capacity: int = 1_000_000
    """Replay capacity [transitions] (§2.5)."""
    warmup_steps: int = 10
    """Env steps of every world with uniformly random actions before the actor acts and updates begin."""
    exploration_std: float = 0.3
    """Largest stationary std of the exploration noise on the torques in action space (and on the gain logits) [-];
    each world draws its own, uniform in [``exploration_std_min``, this], at every episode start
    (``models.ExplorationNoise``)."""
    exploration_std_min: float = 0.05
    """Least per-world std of the exploration noise [-]."""
    noise_theta: float = 0.15
    """Mean reversion of the exploration noise per control step (an Ornstein–Uhlenbeck process, DDPG's 0.15: its
    correlation lasts ~7 steps, 0.13 s); 1 is white Gaussian noise."""
    w_modality: float = 0.1
    """λ of eq. 5: weight of Σ α_i c_i R_modality,i in the reward."""
    fresh_vision_reward: bool = True
    """Pay the c_vision share of eq. 3's R_perception (ω1 · 0.5 · c_vision) when a batch is sampled, with the online
    c_vision of s_t, as eq. 5's term is; the replay stores the rest of the env's reward. c_vision is this learner's
    own output and moves as its heads learn, so the one paid when a step was taken misprices every older
    transition, and the demonstrations (recorded by the untrained learner) for the whole run; off: the reward as the
    env paid it."""
    w_pose: float = 1.0
    w_orientation: float = 0.1
    """Weight of the orientation loss (1 − cos of the fused estimate's error, in [0, 2]) beside the pose loss (m²)."""
    w_contrastive: float = 0.1
    w_confidence: float = 0.1
    feature_dim: int = 64
    hidden_dims: tuple[int, ...] = (256, 256)
    use_rgb: bool = True
    """f_v reads the RGB-D image, colour and depth (the camera of Table 2), so that light, visual noise and texture
    reach the learner; off, the depth alone. Colour is stored as uint8 in the replay."""
    perception_from_td: bool = True
    """The critic's TD error trains the encoders beside the perception's own losses (pose, orientation, contrastive,
    confidence); off: the critic reads a detached state, and the encoders learn from their own losses alone."""
    symlog_inputs: bool = False
    """f_f reads the wrench, and g_SNR each modality's mean, through ``symlog`` (``perception.Perception``); off: as
    they come, in newtons and newton-metres."""
    flat_readout: bool = False
    """f_v's feature also reads its last feature map flattened (linear, LayerNorm, tanh: DrQ's head), beside the
    spatial-softmax keypoints and the channel means (``perception.VisionEncoder``); off: those summaries alone."""
    max_grad_norm: float = 10.0
    """Clip of the gradient norm of the critic's step (critic and perception together, unless
    ``perception_max_grad_norm``) and of the actor's."""
    perception_max_grad_norm: float | None = None
    """Clip the perception's gradient norm on its own at this value, and the critic's on its own at
    ``max_grad_norm``; None: one clip over both, so that the larger of the two shrinks the other's step too."""
    return_steps: int = 1
    """n of the n-step TD target ``Σ_{k<m} γ^k r_{t+k} + γ^m Q'(s_{t+m})``, m ≤ n stopping at an episode's end and at
    the newest stored step; 1 is DDPG's one-step target."""
    critics: int = 1
    """Q heads of the critic, each an MLP of ``hidden_dims`` with its own target; with two or more, the TD target and
    the actor's objective read the lowest of their values (clipped double-Q, Fujimoto et al. 2018); 1 is DDPG's."""
    critic_bins: int = 0
    """0: each Q head outputs Q (DDPG's critic); 2 or more: a categorical distribution of Q over this many evenly
    spaced values of ``value_range``, trained by cross-entropy against the projected target (C51, Bellemare et al.
    2017; as FastTD3's critic)."""
    value_range: tuple[float, float] = (-10.0, 30.0)
    """The lowest and highest Q of a categorical critic [reward units]. Under the ``paper`` reward arm a step pays at
    most ω1 + λ + η λ0 = 0.25 (R_perception, eq. 5's term, the curiosity bonus) and at least −0.06 (the energy term,
    ω2 · 6), a success 1 once, so at γ = 0.99 Q lies in [−6, 26]; the ``shaped`` arm's staging pays up to ~1.3 a step
    (the ``aligned`` arm's 0.2 more) and needs a wider range."""
    target_noise: float = 0.0
    """Std of the Gaussian noise on the target action in the TD target (target policy smoothing, Fujimoto et al.
    2018), in action units, clipped at ``target_noise_clip``; 0: none, as DDPG."""
    target_noise_clip: float = 0.5
    """Bound of the target policy smoothing noise [action units]."""
    target_every_step: bool = False
    """Polyak-update the targets after every critic step; off: after every actor step (every ``policy_delay`` critic
    steps, so the targets move at τ / ``policy_delay`` a critic step)."""
    cuda_graph: bool = False
    """On a CUDA device (one process), capture the gradient steps of an iteration as one CUDA graph and replay it:
    the same arithmetic without the launch of every op (on the CPU, and under ``torchrun``, the steps run eagerly;
    ``tests/test_cuda.py`` checks it against eager steps on a GPU)."""
    asymmetric_critic: bool = True
    """The critic (and its target) also reads the privileged target pose — its world pose and its offset from the
    TCP — which the simulator knows and the deployed policy never needs (asymmetric actor-critic, Pinto et al. 2017):
    Q of the dense reach and lift terms then does not wait on the encoders' pose estimate. The actor reads the state
    of eq. 1 only, in every variant."""
    privileged_actor: bool = False
    """Diagnostic, not the method: the actor also reads the true target pose and its offset from the TCP, so that a run
    shows what the task, the reward and the learner can reach with perfect perception — the ceiling of every variant.
    Its policy needs the simulator's ``privileged`` group and cannot be deployed."""
    privileged_alignment: bool = False
    """Diagnostic: the privileged inputs (the asymmetric critic's and a privileged actor's) also hold the env's
    ``alignment`` group, cos kΔ and sin kΔ of the turn Δ from the fingers' closing axis to the target's narrow side
    (k its fold), which the target's pose alone gives only with the object's shape: what the scripted grasp reads
    to turn the wrist."""
    gain_fusion: bool = False
    """The previous gains α also modulate the fusion weights, ``w ∝ β α`` (Figure 1's "the gain parameters feedback
    adjust the modal fusion weights at the next moment"). Off, the method's eq. 9: ``f̂ = Σ β_i f_i``, and α acts
    through eq. 5's reward term and the action (eq. 2); on, a saturated α hides every modality but one from the
    actor."""
    gain_floor: float = 0.0
    """Least policy-chosen gain α_i of each modality, in [0, 1/3): ``α = φ + (1 − 3φ) softmax(·)``. 0 is the method's
    softmax. Not the method: a floor keeps every modality in the fused feature when the softmax saturates (α gates
    the fused feature the actor reads, ``w ∝ β α``; ``results/gpu/h100_side_by_side`` shows a saturated run)."""

    demo_episodes: int = 0
    """Episodes of the task's scripted controller (``arm_warp.sim.scripted``, which reads the true object pose: the
    grasp, or the place or assembly after it) recorded in every world before training into a buffer of their own
    (``demonstrations.py``), from which every gradient step draws a share ``demo_share`` of its batch (DDPG from
    demonstrations, Večerík et al. 2017): sparse rewards then reach the critic from the first update. 0: none, DDPG as
    in §2.5."""
    demo_share: float = 0.25
    """Share of every batch drawn from the demonstrations (when ``demo_episodes`` recorded some) [-]."""
    demo_bc_weight: float = 0.0
    """Weight of the Q-filtered behaviour cloning of the demonstrations in the actor's loss (Nair et al. 2018,
    ``dpg_ddpg.behaviour_cloning_loss``: the torques and the gripper command, where the critic rates the demonstrated
    action above the policy's); 0: none, the actor maximises Q alone."""
    demo_bc_filter: bool = True
    """Clone only the demonstrated actions the critic rates above the policy's (Nair et al.'s Q filter); off, every
    demonstrated action, whatever the critic makes of it (as TD3+BC clones its data, Fujimoto & Gu 2021)."""

    def validate(self) -> None:
        """One ``ValueError`` sentence for a setting the learner cannot run with."""
        counts = (
            "batch_size",
            "updates_per_iteration",
            "policy_delay",
            "buffer_capacity",
            "feature_dim",
            "return_steps",
            "critics",
        )
        for name in counts:
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        if self.demo_episodes < 0:
            raise ValueError(f"demo_episodes must be 0 or more, got {self.demo_episodes}")
        if self.demo_bc_weight < 0.0:
            raise ValueError(f"demo_bc_weight must be 0 or more, got {self.demo_bc_weight}")
        if not 0.0 <= self.demo_share < 1.0:
            raise ValueError(f"demo_share must lie in [0, 1), got {self.demo_share}")
        if self.warmup_steps < 0:
            raise ValueError(f"warmup_steps must be 0 or more, got {self.warmup_steps}")
        if not self.hidden_dims or min(self.hidden_dims) < 1:
            raise ValueError(f"hidden_dims must be one or more widths of at least 1, got {self.hidden_dims}")
        if not 0.0 <= self.gamma <= 1.0 or not 0.0 < self.tau <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1] and tau in (0, 1], got {self.gamma} and {self.tau}")
        rates = ("actor_learning_rate", "critic_learning_rate", "perception_learning_rate", "curiosity_learning_rate")
        for name in (*rates, "max_grad_norm", "target_noise_clip"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be above 0, got {getattr(self, name)}")
        if self.perception_max_grad_norm is not None and not self.perception_max_grad_norm > 0.0:
            raise ValueError(f"perception_max_grad_norm must be above 0 or unset, got {self.perception_max_grad_norm}")
        if self.critic_bins == 1 or self.critic_bins < 0:
            raise ValueError(f"critic_bins must be 0 (a scalar Q) or at least 2, got {self.critic_bins}")
        if len(self.value_range) != 2 or not self.value_range[0] < self.value_range[1]:
            raise ValueError(f"value_range must be two values, low < high, got {self.value_range}")
        if self.target_noise < 0.0:
            raise ValueError(f"target_noise must be 0 or more, got {self.target_noise}")
        if not 0.0 <= self.exploration_std_min <= self.exploration_std:
            raise ValueError(
                f"the exploration stds must satisfy 0 <= exploration_std_min <= exploration_std, got "
                f"{self.exploration_std_min} and {self.exploration_std}"
            )
        if not 0.0 < self.noise_theta <= 1.0:
            raise ValueError(f"noise_theta must lie in (0, 1], got {self.noise_theta}")
        if not 0.0 <= self.gain_floor < 1.0 / 3.0:
            raise ValueError(f"gain_floor must lie in [0, 1/3) (three gains sum to 1), got {self.gain_floor}")


@dataclasses.dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """One training run."""

    variant: Variant = VARIANTS["dpg_ddpg"]
    algorithm: AlgorithmConfig = dataclasses.field(default_factory=AlgorithmConfig)
    steps_per_iteration: int = 8
    """Env steps of every world per iteration (rsl_rl's ``num_steps_per_env``)."""
    save_interval: int = 50
    """Iterations between checkpoints (the last is always saved)."""
    seed: int = 42
    """Seed of Python, NumPy and torch, and (plus the process's rank under ``torchrun``) of every draw of the
    simulation."""

    def validate(self) -> None:
        """One ``ValueError`` sentence for a setting the run cannot go with."""
        for name in ("steps_per_iteration", "save_interval"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        self.algorithm.validate()

    def with_algorithm(self, **changes) -> TrainConfig:
        """This configuration with the fields ``changes`` of its ``AlgorithmConfig`` replaced."""
        return dataclasses.replace(self, algorithm=dataclasses.replace(self.algorithm, **changes))


def observation_groups(config: TrainConfig) -> dict[str, list[str]]:
    """rsl_rl's ``obs_groups`` of a run: the env's observation groups that the actor reads (its inputs, in order: the
    state of eq. 1 is built from them, and the exported policy takes them as its arguments), those the critic reads,
    and those the perception's losses and eq. 5's term read of s_t (``perception``: the pose label, the target's
    visibility that masks it, the object for the contrastive positives and its symmetry for the orientation error,
    the confidences)."""
    a, v = config.algorithm, config.variant
    privileged = ["privileged", *(["alignment"] if a.privileged_alignment else [])]
    actor = [
        "proprio",
        "gripper",
        *(["confidence"] if v.confidence_state else []),
        *(["gains"] if a.gain_fusion else []),
        "depth",
        *(["rgb"] if a.use_rgb else []),
        "wrench",
        "lidar",
        "quality",
        *(privileged if a.privileged_actor else []),
    ]
    critic = [g for g in actor if g not in privileged] + (privileged if a.asymmetric_critic else [])
    return {
        "actor": actor,
        "critic": critic,
        "perception": ["target_camera", "visibility", "object_id", "object_symmetry", "confidence"],
    }


def to_rsl_rl(config: TrainConfig) -> dict:
    """The runner dict of rsl_rl for ``config`` (the only conversion; the algorithm rebuilds the dataclasses)."""
    from .dpg_ddpg import DpgDdpg

    return {
        "num_steps_per_env": config.steps_per_iteration,
        "save_interval": config.save_interval,
        "obs_groups": observation_groups(config),
        "algorithm": {"class_name": DpgDdpg, "train_config": dataclasses.asdict(config)},
        "logger": "tensorboard",
        "check_for_nan": True,
        "run_name": config.variant.name,
    }


def from_dict(data: dict) -> TrainConfig:
    """The config a checkpoint saved. Fields it lacks take the value that reproduces the checkpoint's learner: a plain
    critic without ``asymmetric_critic``, white noise of one std in every world without ``noise_theta``, gains that
    modulate the fusion without ``gain_fusion``."""
    saved = data["algorithm"]
    white = {"noise_theta": 1.0, "exploration_std_min": saved.get("exploration_std", 0.1)}
    older = {"asymmetric_critic": False, "gain_fusion": True, **white}
    algorithm = {**older, **saved, "hidden_dims": tuple(saved["hidden_dims"])}
    if "value_range" in saved:
        algorithm["value_range"] = tuple(saved["value_range"])
    variant = dict(data["variant"])
    if "perception_modules" in variant:  # one switch for the confidences in the state and the contrastive loss
        variant["confidence_state"] = variant["contrastive"] = variant.pop("perception_modules")
    return TrainConfig(
        variant=Variant(**variant),
        algorithm=AlgorithmConfig(**algorithm),
        steps_per_iteration=data["steps_per_iteration"],
        save_interval=data["save_interval"],
        seed=data.get("seed", TrainConfig.seed),
    )
