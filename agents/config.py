"""Typed training configuration, loaded from TOML, and the four algorithms as presets.

A run is one :class:`RunConfig`. The algorithm name does not select different code: it sets
defaults and then checks that the configuration really is that algorithm (the paper's four;
their table, :data:`~pomsrl.agents.algorithms.ALGORITHMS`, is the one list of the names):

=============  ======================  ===========  ===================
algo           reward                  replay       observation
=============  ======================  ===========  ===================
``ddpg``       r                       uniform/per  s (h = 1)
``rrs-sddpg``  r + eta * rho, eta > 0  uniform/per  s (h = 1)
``rper-sddpg`` r                       rper         s (h = 1)
``pom-sddpg``  r + eta * rho, eta > 0  rper         s^h (h = hrz + 1)
=============  ======================  ===========  ===================

TOML layout: top-level ``algo``, ``seed``, ``eta`` and the tables ``[env]``, ``[agent]``,
``[replay]``, ``[train]`` with the fields of the dataclasses below. One file can serve all four
algorithms with values of their own: a table ``[algos.NAME]`` (e.g. ``[algos.rrs-sddpg.replay]``)
holds keys that apply only when NAME is trained, over the file's shared ones. Precedence, lowest
first: the algorithm's preset, the file's shared values, its ``[algos.NAME]`` table, the
command line (``--algo``, ``--seed``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
import typing
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pomsrl.agents.algorithms import ALGORITHMS, BASELINE
from pomsrl.agents.choices import HISTORY_ENCODERS, INPUT_NORMS
from pomsrl.agents.errors import AgentConfigError
from pomsrl.agents.learners import LEARNERS
from pomsrl.agents.losses import CRITIC_LOSSES
from pomsrl.agents.noise import NOISES
from pomsrl.agents.replay import BUFFERS
from pomsrl.agents.replay.robustness_score import SCORE_NORMS
from pomsrl.agents.replay.rper import PRIORITY_READINGS
from pomsrl.agents.shaping import SHAPINGS
from pomsrl.errors import check_known_keys


@dataclass(frozen=True)
class EnvConfig:
    """Which Gymnasium environment to train on."""

    id: str = "Pendulum-v1"
    """Gymnasium id; ``"module:Id"`` imports ``module`` first (e.g. to register pomsrl/CarFollowing-v0)."""
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    """Keyword arguments for ``gymnasium.make``."""
    max_episode_steps: int = 0
    """Time limit in steps; 0 keeps the environment's own."""


@dataclass(frozen=True)
class AgentConfig:
    """The learner, its networks, optimisation, stabilisers and exploration.

    The stabilisers are off by default (plain DDPG, Lillicrap et al. 2016); the shipped
    car-following config turns on those that measured best (docs/agents.md, "Learning").
    """

    actor_hidden: tuple[int, ...] = (64, 64)
    """Hidden layer sizes of the actor."""
    critic_hidden: tuple[int, ...] = (64, 64)
    """Hidden layer sizes of the critic."""
    actor_lr: float = 1e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critic."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Soft target update rate."""
    batch_size: int = 256
    """Minibatch size of one update."""
    history: int = 1
    """h, states stacked into one observation: 1 = plain MDP, 0 = the spec's horizon in steps + 1."""
    history_encoder: str = "dense"
    """How actor and critics read the h states (agents.choices.HISTORY_ENCODERS): "dense" (the
    MLP's first layer over all h * d entries), "conv" (a learned temporal convolution: one linear
    map and ReLU shared by windows of 9 states every 8) or "pool" (the means of blocks of 4 older
    states); "conv" and "pool" feed the newest state in full as well. Needs h >= 2."""
    reward_scale: float = 1.0
    """The critic learns from reward * reward_scale (returns are reported unscaled)."""
    critic_loss: str = "mse"
    """Critic loss on the TD error: "mse" (the paper's eq. 13) or "huber" (robust to large errors)."""
    huber_delta: float = 1.0
    """Where the Huber loss turns from quadratic to linear (scaled reward units)."""
    grad_clip: float = 0.0
    """Largest global gradient norm of each network's update; 0 = no clipping."""
    actor_reg: float = 0.0
    """Weight of the mean squared pre-tanh actor output in the actor loss (keeps it off saturation)."""
    actor_reg_weights: tuple[float, ...] = ()
    """Per action dimension, a factor on ``actor_reg`` (e.g. [1, 100]: the second action is held
    100x harder at 0); empty = 1 for every dimension. An action whose best value is 0 almost
    everywhere (lane keeping's steering) is otherwise learned as a small state-dependent bias."""
    target_noise: float = 0.0
    """TD3 target policy smoothing: std of the noise on the target action; 0 = off."""
    target_noise_clip: float = 0.5
    """TD3: the target noise is clipped to [-clip, clip]."""
    twin_critics: bool = False
    """TD3 clipped double Q: two critics, the target takes their minimum."""
    target_min_weight: float = 1.0
    """With twin critics, the TD target's weight on their minimum; the rest goes to their mean.
    1 = TD3's minimum. The minimum's downward bias grows with the critics' disagreement, which
    is largest in the states a cautious policy rarely visits, so it can keep such a policy away
    from them (the car-following agents stopped 2-11 m behind a stopped leader). Measured there,
    0.75 helped ddpg and hurt rrs-sddpg and rper-sddpg (docs/agents.md), hence the default."""
    policy_delay: int = 1
    """TD3: update the actor and the targets every k critic updates."""
    input_norm: str = "none"
    """Input standardisation of actor and critic: "none", or "warmup": each observation entry's
    mean and standard deviation over the states of the warm-up (train.learning_starts steps),
    fixed from then on and saved with the policy."""
    noise: str = "gaussian"
    """Exploration noise: "gaussian" or "ou"."""
    noise_std: float = 0.1
    """Noise standard deviation in the normalised action space [-1, 1]."""
    noise_weights: tuple[float, ...] = ()
    """Per action dimension, a factor on ``noise_std`` (e.g. [1, 0.1]: the second action explores
    with a tenth of the noise); empty = 1 for every dimension. Correlated (OU) noise on lane
    keeping's steering drives the car off the road (measured: 151 off-road training episodes
    in 150k steps against 12 with Gaussian noise), while on acceleration it is what explores
    a slow approach."""
    ou_theta: float = 0.15
    """Mean reversion rate of OU noise."""
    ou_dt: float = 1e-2
    """Time step of OU noise."""
    learner: str = "ddpg"
    """Which learner trains (pomsrl.agents.learners.LEARNERS): "ddpg", DDPG with TD3's options
    above, the learner of all four algorithms; another package may register its own."""


@dataclass(frozen=True)
class ReplayConfig:
    """Replay buffer kind and its parameters."""

    kind: str = "uniform"
    """"uniform", "per" (Schaul et al. proportional) or "rper" (the paper's robustness ranks)."""
    capacity: int = 200_000
    """Slots in all (about one per transition), split over the environments."""
    alpha: float = 0.6
    """Priority exponent of PER / RPER."""
    beta0: float = 0.4
    """Initial importance-sampling exponent, annealed to 1."""
    beta_steps: int = 0
    """Updates over which beta reaches 1; 0 = the whole run."""
    eps: float = 1e-6
    """PER: added to |TD|."""
    k1: float = 1.0
    """RPER weight of |TD|."""
    k2: float = 1.0
    """RPER weight of the normalised reward."""
    k3: float = 1.0
    """RPER weight of the robustness rho."""
    score_norm: str = "zscore"
    """RPER normalisation of the three terms: "zscore" (each term to unit spread) or "printed"."""
    priority: str = "rank"
    """RPER priority: "rank" (coherent, p = 1/rank) or "inverse-score" (printed, p = 1/score)."""
    n_step: int = 1
    """Rewards per TD target (n-step returns, Sutton & Barto 2018 ch. 7; Barth-Maron et al. 2018
    use them in D4PG): y = sum_{k<m} gamma^k r_{t+k} + gamma^m Q'(s_{t+m}), m = n or fewer where
    the episode ends; 1 = DDPG's one-step target. Uncorrected off-policy: the rewards come from
    the exploring policy."""
    resort_every: int = 100
    """RPER: full re-sort and score statistics refresh every K updates."""
    score_floor: float = 1e-3
    """RPER inverse-score reading: scores below this are raised to it."""


@dataclass(frozen=True)
class TrainConfig:
    """Training budget, schedule (SB3-style), checkpoints and evaluation."""

    total_steps: int = 20_000
    """Environment steps (transitions over all environments)."""
    learning_starts: int = 10_000
    """Steps of uniformly random actions before the first update."""
    n_envs: int = 1
    """Environments stepped together in this process (a Gymnasium SyncVectorEnv)."""
    train_freq: int = 1
    """Vector steps (n_envs transitions each) between two rounds of updates."""
    gradient_steps: int = 1
    """Updates per round."""
    checkpoint_every: int = 10_000
    """Write a checkpoint every K environment steps (and at the end)."""
    eval_every: int = 0
    """Evaluate on the validation seeds every K environment steps and keep the best policy; 0 = only at the end."""
    eval_episodes: int = 10
    """Episodes per evaluation."""
    validation_seed: int = 2_000_000
    """Root seed of the periodic evaluations that choose the best policy."""
    confirm_candidates: int = 1
    """Policies with the best validation returns kept and scored again at the end on
    ``confirm_episodes`` fresh episodes; the best confirmed one becomes ``best.pt``
    (pomsrl.agents.selection). 1 = the best validation, unconfirmed."""
    confirm_episodes: int = 60
    """Episodes per confirmation."""
    confirm_seed: int = 3_000_000
    """Root seed of the confirmation episodes (neither the validation's nor the test's)."""
    eval_seed: int = 1_000_000
    """Root seed of the held-out test episodes (``pomsrl evaluate``, the run's final report)."""
    progress: bool = True
    """Show a progress bar."""
    torch_threads: int = 1
    """Threads of torch's CPU kernels. The networks are small: one thread is fastest, and more
    threads spin against the environment and other runs on a shared machine (measured: an
    update of the 64x64 nets costs 2.7 ms with 1 thread, 34 ms with 2 under load)."""
    rho_key: str = "rho"
    """The info key carrying the monitor's robustness."""
    shield: str = ""
    """Safety shield: "" (none, the default) or a registered name (pomsrl.agents.shield), e.g. "car-following"."""


@dataclass(frozen=True)
class RunConfig:
    """One training run."""

    algo: str = BASELINE
    """One of ALGORITHMS (:mod:`pomsrl.agents.algorithms`)."""
    seed: int = 0
    """Root seed of networks, noise, replay sampling and training episodes."""
    eta: float = 0.0
    """Reward shaping weight: the agent learns from r + eta * shape(rho)."""
    shaping: str = "tanh"
    """How rho enters shaping and RPER (pomsrl.agents.shaping): "tanh" (bounded), "clip" or "raw"."""
    rho_scale: float = 1.0
    """Robustness that counts as large, in the spec's units: tanh(rho / scale), or the clip bound."""
    env: EnvConfig = field(default_factory=EnvConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    @property
    def needs_rho(self) -> bool:
        """Whether the run reads info["rho"] (shaping or RPER with k3 != 0)."""
        return self.eta != 0 or (self.replay.kind == "rper" and self.replay.k3 != 0)


_SECTIONS = {"env": EnvConfig, "agent": AgentConfig, "replay": ReplayConfig, "train": TrainConfig}
_CHOICES: dict[tuple[str, str], Collection[str]] = {
    ("agent", "learner"): LEARNERS,  # the table itself: learners registered later count too
    ("agent", "noise"): tuple(NOISES),
    ("replay", "kind"): tuple(BUFFERS),
    ("replay", "score_norm"): SCORE_NORMS,
    ("replay", "priority"): PRIORITY_READINGS,
    ("agent", "critic_loss"): CRITIC_LOSSES,
    ("agent", "input_norm"): INPUT_NORMS,
    ("agent", "history_encoder"): HISTORY_ENCODERS,
    ("", "shaping"): tuple(SHAPINGS),
}
"""Keys whose values are names from a lookup table (shields are checked when the env exists)."""


def _coerce(value: Any, kind: Any, where: str) -> Any:
    """Check one TOML value against a field type (ints pass as floats, lists as tuples)."""
    origin = typing.get_origin(kind)
    if kind is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if kind in (int, str, bool) and type(value) is kind:
        return value
    if origin is tuple and isinstance(value, list | tuple):
        item = typing.get_args(kind)[0]
        return tuple(_coerce(v, item, f"{where}[{i}]") for i, v in enumerate(value))
    if origin is Mapping and isinstance(value, Mapping):
        return dict(value)
    name = getattr(kind, "__name__", str(kind))
    raise AgentConfigError(f"config key {where} must be {name}, got {value!r}")


def _build(cls: type, values: Mapping[str, Any], section: str) -> Any:
    hints = typing.get_type_hints(cls)
    valid = [f.name for f in dataclasses.fields(cls) if f.name not in _SECTIONS]
    listed = valid + ([*_SECTIONS, PER_ALGORITHM] if cls is RunConfig else [])
    where = f"in [{section}]" if section else "in the top level"
    check_known_keys(values, listed, where, AgentConfigError, what="config key")
    kwargs = {}
    for name in valid:
        if name in values:
            where = f"{section}.{name}" if section else name
            kwargs[name] = _coerce(values[name], hints[name], where)
            choices = _CHOICES.get((section, name))
            if choices and kwargs[name] not in choices:
                raise AgentConfigError(
                    f"config key {where} = {kwargs[name]!r} is not valid; choose one of {', '.join(choices)}"
                )
    return cls(**kwargs)


def _merge(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), Mapping):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


PER_ALGORITHM = "algos"
"""The top-level table of per-algorithm values: ``[algos.NAME]`` applies when NAME is trained."""


def _own_values(values: Mapping[str, Any], algo: str) -> Mapping[str, Any]:
    """The ``[algos.ALGO]`` table of a config (empty if none), after checking the whole ``[algos]`` table."""
    tables = values.get(PER_ALGORITHM, {})
    if not isinstance(tables, Mapping):
        raise AgentConfigError(
            f"config key {PER_ALGORITHM} must be a table of [{PER_ALGORITHM}.NAME] tables, got {tables!r}"
        )
    for name, table in tables.items():
        where = f"[{PER_ALGORITHM}.{name}]"
        if name not in ALGORITHMS:
            raise AgentConfigError(f"{where} names no algorithm; valid: {', '.join(ALGORITHMS)}")
        if not isinstance(table, Mapping):
            raise AgentConfigError(f"{PER_ALGORITHM}.{name} must be a table {where}, got {table!r}")
        if "algo" in table or PER_ALGORITHM in table:
            raise AgentConfigError(f"{where} cannot set algo or {PER_ALGORITHM}: it already belongs to {name}")
    return tables.get(algo, {})


def config_from_dict(values: Mapping[str, Any], algo: str | None = None, seed: int | None = None) -> RunConfig:
    """Build and check a RunConfig; ``algo``/``seed`` (command-line flags) override the file."""
    algo = algo or values.get("algo", BASELINE)
    if algo not in ALGORITHMS:
        raise AgentConfigError(f"unknown algorithm {algo!r}; valid: {', '.join(ALGORITHMS)}")
    shared = {k: v for k, v in values.items() if k != PER_ALGORITHM}
    merged = _merge(_merge(ALGORITHMS[algo].defaults, shared), _own_values(values, algo))
    merged["algo"] = algo
    if seed is not None:
        merged["seed"] = seed
    for name, section in merged.items():
        if name in _SECTIONS and not isinstance(section, Mapping):
            raise AgentConfigError(f"config key {name} must be a table [{name}], got {section!r}")
    sections = {name: _build(cls, merged.get(name, {}), name) for name, cls in _SECTIONS.items()}
    top = {k: v for k, v in merged.items() if k not in _SECTIONS}
    cfg = dataclasses.replace(_build(RunConfig, top, ""), **sections)
    problem = ALGORITHMS[algo].check(cfg)
    if problem:
        raise AgentConfigError(f"algorithm {algo!r}: {problem}")
    _check_ranges(cfg)
    return cfg


def _check_ranges(cfg: RunConfig) -> None:
    a, t, r = cfg.agent, cfg.train, cfg.replay
    _check_finite(cfg)
    rules = [
        (cfg.seed >= 0, f"seed must be >= 0, got {cfg.seed}"),
        (a.history >= 0, f"agent.history must be >= 1 (or 0: from the spec), got {a.history}"),
        (
            a.history <= r.capacity // max(t.n_envs, 1),
            f"agent.history = {a.history} states cannot be stacked from a replay lane of "
            f"{r.capacity // max(t.n_envs, 1)} slots (replay.capacity / train.n_envs); lower it",
        ),
        (a.actor_lr > 0, f"agent.actor_lr must be > 0, got {a.actor_lr}"),
        (a.critic_lr > 0, f"agent.critic_lr must be > 0, got {a.critic_lr}"),
        (all(n >= 1 for n in a.actor_hidden), f"agent.actor_hidden sizes must be >= 1, got {list(a.actor_hidden)}"),
        (all(n >= 1 for n in a.critic_hidden), f"agent.critic_hidden sizes must be >= 1, got {list(a.critic_hidden)}"),
        (
            a.batch_size <= r.capacity,
            f"agent.batch_size = {a.batch_size} exceeds replay.capacity = {r.capacity}: a minibatch is drawn "
            "from the buffer; lower it",
        ),
        (a.noise_std >= 0, f"agent.noise_std must be >= 0, got {a.noise_std}"),
        (a.ou_theta >= 0, f"agent.ou_theta must be >= 0, got {a.ou_theta}"),
        (a.ou_dt > 0, f"agent.ou_dt must be > 0 (the OU noise's time step), got {a.ou_dt}"),
        (r.alpha >= 0, f"replay.alpha must be >= 0, got {r.alpha}"),
        (0 <= r.beta0 <= 1, f"replay.beta0 must be in [0, 1], got {r.beta0}"),
        (r.beta_steps >= 0, f"replay.beta_steps must be >= 0 (0 = the whole run), got {r.beta_steps}"),
        (r.eps >= 0, f"replay.eps must be >= 0 (added to |TD|), got {r.eps}"),
        (r.resort_every >= 1, f"replay.resort_every must be >= 1 update, got {r.resort_every}"),
        (r.score_floor > 0, f"replay.score_floor must be > 0, got {r.score_floor}"),
        (
            cfg.env.max_episode_steps >= 0,
            f"env.max_episode_steps must be >= 0 (0 = the env's own), got {cfg.env.max_episode_steps}",
        ),
        (t.learning_starts >= 0, f"train.learning_starts must be >= 0, got {t.learning_starts}"),
        (
            min(t.validation_seed, t.confirm_seed, t.eval_seed) >= 0,
            "train.validation_seed, confirm_seed and eval_seed must be >= 0",
        ),
        (
            a.history_encoder == "dense" or a.history != 1,
            f'agent.history_encoder = "{a.history_encoder}" reads an h-history; with agent.history = 1 use "dense"',
        ),
        (a.batch_size >= 1, f"agent.batch_size must be >= 1, got {a.batch_size}"),
        (0 < a.tau <= 1, f"agent.tau must be in (0, 1], got {a.tau}"),
        (0 <= a.gamma <= 1, f"agent.gamma must be in [0, 1], got {a.gamma}"),
        (a.reward_scale > 0, f"agent.reward_scale must be > 0, got {a.reward_scale}"),
        (a.huber_delta > 0, f"agent.huber_delta must be > 0, got {a.huber_delta}"),
        (a.grad_clip >= 0, f"agent.grad_clip must be >= 0 (0 = off), got {a.grad_clip}"),
        (a.actor_reg >= 0, f"agent.actor_reg must be >= 0, got {a.actor_reg}"),
        (all(w >= 0 for w in a.actor_reg_weights), f"agent.actor_reg_weights must be >= 0, got {a.actor_reg_weights}"),
        (
            not a.actor_reg_weights or a.actor_reg > 0,
            "agent.actor_reg_weights are factors on agent.actor_reg, which is 0: set actor_reg > 0 or leave them out",
        ),
        (all(w >= 0 for w in a.noise_weights), f"agent.noise_weights must be >= 0, got {a.noise_weights}"),
        (a.target_noise >= 0 and a.target_noise_clip >= 0, "agent.target_noise and target_noise_clip must be >= 0"),
        (a.policy_delay >= 1, f"agent.policy_delay must be >= 1, got {a.policy_delay}"),
        (0 <= a.target_min_weight <= 1, f"agent.target_min_weight must be in [0, 1], got {a.target_min_weight}"),
        (
            a.twin_critics or a.target_min_weight == 1,
            "agent.target_min_weight mixes the minimum and mean of twin critics: "
            "set twin_critics = true or leave it out",
        ),
        (cfg.rho_scale > 0, f"rho_scale must be > 0 (robustness units), got {cfg.rho_scale}"),
        (r.n_step >= 1, f"replay.n_step must be >= 1 (rewards per TD target; 1 = one-step), got {r.n_step}"),
        (r.capacity >= 2 * t.n_envs, f"replay.capacity must be >= 2 slots per environment, got {r.capacity}"),
        (t.n_envs >= 1, f"train.n_envs must be >= 1, got {t.n_envs}"),
        (t.train_freq >= 1, f"train.train_freq must be >= 1 vector step, got {t.train_freq}"),
        (t.gradient_steps >= 1, f"train.gradient_steps must be >= 1, got {t.gradient_steps}"),
        (t.checkpoint_every >= 1, f"train.checkpoint_every must be >= 1 step, got {t.checkpoint_every}"),
        (t.eval_every >= 0, f"train.eval_every must be >= 0 steps (0 = only at the end), got {t.eval_every}"),
        (t.eval_episodes >= 1, f"train.eval_episodes must be >= 1, got {t.eval_episodes}"),
        (
            t.confirm_candidates >= 1,
            f"train.confirm_candidates must be >= 1 (1 = no confirmation), got {t.confirm_candidates}",
        ),
        (t.confirm_episodes >= 1, f"train.confirm_episodes must be >= 1, got {t.confirm_episodes}"),
        (
            t.confirm_seed not in (t.validation_seed, t.eval_seed),
            f"train.confirm_seed {t.confirm_seed} repeats the validation or test episodes: confirmation needs "
            "episodes of its own (pick another root seed)",
        ),
        (t.total_steps >= 1, f"train.total_steps must be >= 1, got {t.total_steps}"),
        (
            1 <= t.torch_threads <= MAX_TORCH_THREADS,
            f"train.torch_threads must be in [1, {MAX_TORCH_THREADS}] (1 is fastest for these networks), "
            f"got {t.torch_threads}",
        ),
        (
            r.priority != "inverse-score" or r.score_norm == "printed",
            'replay.priority = "inverse-score" is the printed reading: pair it with score_norm = "printed"',
        ),
    ]
    for ok, message in rules:
        if not ok:
            raise AgentConfigError(message)


MAX_TORCH_THREADS = 256
"""More CPU threads than any machine here has: torch's thread pool fails to start them (a crash)."""


def _check_finite(cfg: RunConfig) -> None:
    """Every float of the config is a number: NaN passes no range check unnoticed, inf none usefully."""
    sections: dict[str, Any] = {
        "": cfg,
        "env.": cfg.env,
        "agent.": cfg.agent,
        "replay.": cfg.replay,
        "train.": cfg.train,
    }
    for prefix, section in sections.items():
        for item in dataclasses.fields(section):
            value = getattr(section, item.name)
            values = value if isinstance(value, tuple) else (value,)
            if any(isinstance(v, float) and not math.isfinite(v) for v in values):
                raise AgentConfigError(f"config key {prefix}{item.name} must be a finite number, got {value!r}")


def memory_estimate(cfg: RunConfig, state_size: int, action_dim: int, history: int) -> dict[str, int]:
    """Bytes a run of ``cfg`` allocates, by part, for states of ``state_size`` numbers (the replay
    buffer, the networks with their targets, gradients and Adam moments, one update's minibatch)."""
    a, r = cfg.agent, cfg.replay
    obs = history * state_size
    per_slot = 4 * state_size + 4 * action_dim + 4 * 2 + 2 + 8 + (8 * 4 if r.kind != "uniform" else 0)
    actor = _parameters([obs, *a.actor_hidden, action_dim])
    critic = _parameters([obs + action_dim, *a.critic_hidden, 1]) * (2 if a.twin_critics else 1)
    width = max((*a.actor_hidden, *a.critic_hidden, 1))
    batch = a.batch_size * (4 * (2 * obs + action_dim + 4) * 3 + 4 * width * 16)
    return {"replay buffer": r.capacity * per_slot, "networks": 4 * 5 * (actor + critic), "minibatch": batch}


def _parameters(sizes: list[int]) -> int:
    return sum((fan_in + 1) * fan_out for fan_in, fan_out in zip(sizes, sizes[1:]))


def check_memory(cfg: RunConfig, state_size: int, action_dim: int, history: int) -> None:
    """Refuse, with the estimate, a run that would need more memory than this machine has free
    (the kernel would kill it mid-run without a message)."""
    parts = memory_estimate(cfg, state_size, action_dim, history)
    needed, available = sum(parts.values()), available_memory()
    if available is not None and needed > available:
        detail = ", ".join(f"{name} {size / 2**30:.3g} GiB" for name, size in parts.items())
        raise AgentConfigError(
            f"this run needs about {needed / 2**30:.3g} GiB ({detail}) but {available / 2**30:.3g} GiB are "
            "available; lower replay.capacity, agent.batch_size, agent.history or the hidden sizes"
        )


def available_memory() -> int | None:
    """Bytes this process may still allocate: free memory, or its address-space limit if lower."""
    free = None
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    free = int(line.split()[1]) * 1024
    except OSError:
        pass
    if free is None and hasattr(os, "sysconf"):
        try:
            free = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError):
            free = None
    try:
        import resource

        limit = resource.getrlimit(resource.RLIMIT_AS)[0]
        if limit != resource.RLIM_INFINITY:
            free = limit if free is None else min(free, limit)
    except (ImportError, OSError):
        pass
    return free


FILE_SUFFIXES = (".toml", ".ssp", ".json", ".json5", ".yaml", ".yml", ".fmu", ".csv", ".npz", ".pt")
"""A string in ``[env] kwargs`` ending in one of these is a file, relative to the config file."""


def load_config(path: str | Path, algo: str | None = None, seed: int | None = None) -> RunConfig:
    """Read a TOML file into a checked RunConfig.

    File names in ``[env] kwargs`` (``scenario = "my_scenario.toml"``) are relative to the
    config file's folder, not to wherever the command runs, so a config and its scenario can
    be moved together; the resolved config saved with a run holds absolute paths.
    """
    path = Path(path)
    try:
        values = tomllib.loads(path.read_text())
    except FileNotFoundError as error:
        raise AgentConfigError(f"config file {path} does not exist") from error
    except tomllib.TOMLDecodeError as error:
        raise AgentConfigError(f"config file {path} is not valid TOML: {error}") from error
    try:
        return config_from_dict(_files_relative_to(values, path.resolve().parent), algo=algo, seed=seed)
    except AgentConfigError as error:
        raise AgentConfigError(f"{path}: {error}") from error


def _files_relative_to(values: Mapping[str, Any], folder: Path) -> Mapping[str, Any]:
    """``values`` with each relative file name in ``[env] kwargs`` made absolute under ``folder``.

    Names without a file suffix (a shipped scenario's name, ``car_following``) are left alone.
    """
    env = values.get("env")
    if not isinstance(env, Mapping) or not isinstance(env.get("kwargs"), Mapping):
        return values
    kwargs = env["kwargs"]

    def resolve(value: Any) -> Any:
        if not isinstance(value, str) or Path(value).suffix.lower() not in FILE_SUFFIXES:
            return value
        file = Path(value).expanduser()
        return value if file.is_absolute() else str((folder / file).resolve())

    return {**values, "env": {**env, "kwargs": {key: resolve(value) for key, value in kwargs.items()}}}


def config_to_dict(cfg: RunConfig) -> dict[str, Any]:
    """Plain TOML-writable dict of a RunConfig (the resolved config saved with each run)."""

    def plain(value: Any) -> Any:
        if isinstance(value, tuple):
            return list(value)
        if isinstance(value, Mapping):
            return {k: plain(v) for k, v in value.items()}
        return value

    return plain(dataclasses.asdict(cfg))
