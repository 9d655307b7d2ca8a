"""The training loop: several environments act, every transition is stored, updates run on a schedule.

One *vector step* steps the ``train.n_envs`` environments of a Gymnasium ``SyncVectorEnv``
once each (n transitions); every ``train_freq`` vector steps the agent makes
``gradient_steps`` updates (SB3's schedule). Each finished environment starts the next
training episode at once, with the seed of that episode (``train_episode_seed(seed, i)``), so
every episode is reproducible from the run seed. Every ``eval_every`` steps the deterministic
policy is evaluated on the validation seeds and the best one is kept (``best.pt``); at the end
the ``confirm_candidates`` best validated policies are scored again on fresh episodes and the
best of those becomes ``best.pt`` (:mod:`pomsrl.agents.selection`), which is then evaluated on
the held-out test seeds.

A run folder holds ``config.toml`` (the resolved configuration), ``checkpoint.pt`` (written
atomically every ``checkpoint_every`` steps and at the end), ``best.pt``, ``metrics.jsonl``,
``train.csv``, ``eval.csv``, ``confirm.csv``, ``test.csv`` and ``tensorboard/``. ``resume(run_dir)`` after a
kill -9 continues exactly as the uninterrupted run would have: networks, optimisers, replay
(with priorities), noise, every random generator and the counters are restored, and the
episodes that were running are replayed to the same state from their seeds and the actions
taken (the environments are deterministic given both; a mismatch is refused).

A run stopped before its first checkpoint (a kill -9 in the warm-up, a full disk) has nothing to
continue from: ``resume`` then starts it again from step 0 in the same folder, with its own
config, after removing every output the stopped process wrote (metrics, TensorBoard events,
best.pt, unfinished checkpoint files), so nothing of the two attempts mixes. It logs that it did.
"""

from __future__ import annotations

import errno
import logging
import math
import shutil
import time
import tomllib
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w
import torch

from pomsrl.agents.checkpoint import (
    BEST_NAME,
    CHECKPOINT_NAME,
    check_compatible,
    load_checkpoint,
    require,
    save_checkpoint,
)
from pomsrl.agents.config import RunConfig, check_memory, config_from_dict, config_to_dict
from pomsrl.agents.episode import TIME_LIMIT, EpisodeStats, outcome, outcome_group, read_rho
from pomsrl.agents.errors import AgentConfigError, CheckpointError, TrainingDivergedError
from pomsrl.agents.evaluation import evaluate_policy, summarise
from pomsrl.agents.gym_setup import ActionScaler, boxes, make_env, make_vector_env
from pomsrl.agents.history import RollingHistory, resolve_history
from pomsrl.agents.learners import Learner, make_learner
from pomsrl.agents.metrics import TIMING_NAME, MetricsLog, write_timing
from pomsrl.agents.networks import input_statistics
from pomsrl.agents.noise import NOISES, per_action_sigma
from pomsrl.agents.replay import make_buffer
from pomsrl.agents.seeding import (
    component_seed,
    global_rng_states,
    set_global_rng_states,
    set_random_seed,
    train_episode_seed,
)
from pomsrl.agents.selection import Candidate, Candidates, confirm
from pomsrl.agents.shaping import robustness_term
from pomsrl.agents.shield import Shield, make_shield, shielded
from pomsrl.folder_claim import claim_folder

log = logging.getLogger(__name__)

CONFIG_NAME = "config.toml"
TRAINING = "pomsrl training"
"""What a training names itself as in its run folders' claims (:mod:`pomsrl.folder_claim`)."""
_CHECKPOINT_KEYS = (
    *("compatibility", "agent", "buffer", "noise", "rng", "running", "states", "rolling", "losses", "counters"),
    "best_evaluation",
)
_COUNTER_KEYS = ("step", "vector_steps", "updates", "episodes_started", "episodes_done", "shield_interventions")
"""What :meth:`Trainer.restore` reads from a checkpoint (refused, naming the file, when missing)."""
RUN_OUTPUTS = (
    "metrics.jsonl",
    "train.csv",
    "eval.csv",
    "confirm.csv",
    "test.csv",
    TIMING_NAME,
    "tensorboard",
    BEST_NAME,
)
"""What training writes into a run folder besides config.toml and the checkpoints."""
_FULL = (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)
_INFO_KEYS = ("terminated_by", "fmu_error", "monitor_error")


@dataclass
class TrainResult:
    """Where a run ended, its chosen policy's validation and its held-out test evaluation."""

    run_dir: Path
    episodes: int
    steps: int
    updates: int
    shield_interventions: int
    validation: dict[str, float]
    evaluation: dict[str, float]
    wall_s: float
    """Training wall time, summed over the process that started the run and those that resumed it."""


@dataclass
class RunningEpisode:
    """The episode one environment is in: enough to replay it after a resume."""

    episode: int
    seed: int
    stats: EpisodeStats
    actions: list[np.ndarray] = field(default_factory=list)
    """Executed normalised actions so far (replayed from the seed on resume)."""

    def state(self) -> dict[str, Any]:
        return {
            "episode": self.episode,
            "seed": self.seed,
            "stats": self.stats.state(),
            "actions": np.array(self.actions, dtype=np.float32),
        }

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> RunningEpisode:
        return cls(
            int(state["episode"]),
            int(state["seed"]),
            EpisodeStats.from_state(state["stats"]),
            list(np.asarray(state["actions"], dtype=np.float32)),
        )


class Trainer:
    """Everything of one run: environments, learner, buffer, noise, generators and counters.

    The learner is the one ``agent.learner`` names (:mod:`pomsrl.agents.learners`); the trainer
    calls only what :class:`~pomsrl.agents.learners.Learner` declares.

    :param cfg: the resolved configuration.
    :param run_dir: the run folder (must exist).
    :param shield: optional safety shield, see :mod:`pomsrl.agents.shield`.
    """

    def __init__(self, cfg: RunConfig, run_dir: Path, shield: Shield | None = None) -> None:
        self.cfg = cfg
        self.run_dir = run_dir
        set_random_seed(cfg.seed)
        train = cfg.train
        torch.set_num_threads(train.torch_threads)
        self.n = train.n_envs
        self.envs = make_vector_env(cfg.env, self.n)
        single = self.envs.envs[0]
        try:
            self.shield = shield or make_shield(train.shield, single)
            self.history = resolve_history(cfg.agent.history, single)
        except BaseException:
            self.envs.close()
            raise
        self.env_id = cfg.env.id
        observation_space, action_space = boxes(self.envs)
        state_shape = observation_space.shape
        self.action_dim = int(np.prod(action_space.shape))
        self.obs_dim = self.history * int(np.prod(state_shape))
        self.scaler = ActionScaler(action_space)
        self.rolling = RollingHistory(state_shape, self.history, self.n)
        try:  # before any large allocation: an out-of-memory kill says nothing
            check_memory(cfg, int(np.prod(state_shape)), self.action_dim, self.history)
            self.agent: Learner = make_learner(
                cfg.agent.learner, self.obs_dim, self.action_dim, cfg.agent, self.history
            )
        except BaseException:
            self.envs.close()
            raise
        rounds = max(1, (train.total_steps - train.learning_starts) // (self.n * train.train_freq))
        self.buffer = make_buffer(
            cfg.replay,
            state_shape,
            self.action_dim,
            self.history,
            component_seed(cfg.seed, "replay"),
            rounds * train.gradient_steps,
            lanes=self.n,
            gamma=cfg.agent.gamma,
        )
        noise_kwargs = {"theta": cfg.agent.ou_theta, "dt": cfg.agent.ou_dt} if cfg.agent.noise == "ou" else {}
        self.noise = NOISES[cfg.agent.noise](
            self.action_dim,
            per_action_sigma(cfg.agent.noise_std, cfg.agent.noise_weights, self.action_dim),
            component_seed(cfg.seed, "noise"),
            self.n,
            **noise_kwargs,
        )
        self.rng = np.random.default_rng(component_seed(cfg.seed, "warmup"))
        self.states = np.zeros((self.n, *state_shape), dtype=np.float32)
        self.running: list[RunningEpisode] = []
        self.step = 0
        self.vector_steps = 0
        self.updates = 0
        self.episodes_started = 0
        self.episodes_done = 0
        self.shield_interventions = 0
        self.best_score = -math.inf
        self.best_evaluation: dict[str, float] = {}
        self.validated_at = -1  # the step of the latest validation
        self.candidates = Candidates(train.confirm_candidates)
        self.train_s = 0.0  # wall time of the processes that trained this run before this one
        self._process_started = time.monotonic()
        self.losses = {"critic": 0.0, "actor": 0.0, "critic_n": 0, "actor_n": 0}
        self._eval_envs: list[Any] = []

    # -- identity of a run, for refusing incompatible checkpoints ---------------------------
    def compatibility(self) -> dict[str, Any]:
        cfg = self.cfg
        return {
            "algo": cfg.algo,
            "env_id": cfg.env.id,
            "observation_shape": list(boxes(self.envs)[0].shape),
            "action_dim": self.action_dim,
            "history": self.history,
            "actor_hidden": list(cfg.agent.actor_hidden),
            "critic_hidden": list(cfg.agent.critic_hidden),
            "twin_critics": cfg.agent.twin_critics,
            "replay_kind": cfg.replay.kind,
            "replay_priority": cfg.replay.priority if cfg.replay.kind == "rper" else None,
            "replay_capacity": cfg.replay.capacity,
            "n_envs": self.n,
            "noise": cfg.agent.noise,
            "learner": cfg.agent.learner,  # absent in checkpoints before the learners' table: "ddpg"
            # named only when not "dense", so runs from before history encoders stay compatible
            **({"history_encoder": cfg.agent.history_encoder} if cfg.agent.history_encoder != "dense" else {}),
        }

    # -- episodes ------------------------------------------------------------------------------
    def _start_episodes(self, envs: list[int]) -> None:
        """Reset ``envs`` into the next training episodes, in order."""
        seeds: list[int | None] = [None] * self.n
        for env in envs:
            episode = self.episodes_started
            self.episodes_started += 1
            seed = train_episode_seed(self.cfg.seed, episode)
            seeds[env] = seed
            episode_state = RunningEpisode(episode, seed, EpisodeStats(episode=episode))
            if env < len(self.running):
                self.running[env] = episode_state
            else:
                self.running.append(episode_state)
        mask = np.zeros(self.n, dtype=bool)
        mask[envs] = True
        observations, _ = self.envs.reset(seed=seeds, options={"reset_mask": mask})
        for env in envs:
            self.states[env] = observations[env]
            self.rolling.reset(env, observations[env])
            self.noise.reset(env)

    @property
    def warming_up(self) -> bool:
        """Whether this vector step still acts uniformly at random (``train.learning_starts``)."""
        return self.step < self.cfg.train.learning_starts

    def _explore(self, policy_actions: np.ndarray | None) -> np.ndarray:
        """This vector step's proposals: uniform during the warm-up, else mu(s^h) plus noise, in [-1, 1]."""
        if policy_actions is None:
            return self.rng.uniform(-1.0, 1.0, (self.n, self.action_dim)).astype(np.float32)
        return np.clip(policy_actions + self.noise(), -1.0, 1.0).astype(np.float32)

    def _vector_step(
        self, metrics: MetricsLog, observations: np.ndarray, policy_actions: np.ndarray | None
    ) -> list[dict[str, Any]]:
        """Act in every environment once, store the n transitions; returns rows of finished episodes.

        :param observations: s^h of every environment (:meth:`observations`).
        :param policy_actions: mu(s^h) of them (None during the warm-up), computed by the caller: a
            pack of runs computes all its members' in one pass.
        """
        cfg = self.cfg
        proposals = self._explore(policy_actions)
        actions = np.empty_like(proposals)
        intervened = np.zeros(self.n, dtype=bool)
        for env in range(self.n):
            actions[env], intervened[env] = shielded(self.shield, observations[env], proposals[env])
        next_states, rewards, terminated, truncated, infos = self.envs.step(self.scaler.to_env(actions))
        finished, rows = [], []
        for env in range(self.n):
            info = _env_info(infos, env, cfg.train.rho_key)
            rho = read_rho(info, cfg.train.rho_key, cfg.needs_rho, self.env_id)
            term = 0.0 if rho is None else robustness_term(rho, cfg.shaping, cfg.rho_scale)
            reward = float(rewards[env])
            learned = reward + cfg.eta * term if cfg.eta else reward
            self.buffer.add(
                self.states[env],
                actions[env],
                learned,
                next_states[env],
                bool(terminated[env]),
                bool(truncated[env]),
                term,
                lane=env,
            )
            ended_by = outcome(info, bool(terminated[env]), bool(truncated[env]))
            running = self.running[env]
            running.stats.record(reward, rho, bool(intervened[env]), ended_by)
            running.actions.append(actions[env])
            if ended_by is not None:
                finished.append(env)
        self.rolling.push(next_states)
        self.states[:] = next_states
        self.step += self.n
        self.vector_steps += 1
        self.shield_interventions += int(intervened.sum())
        for env in finished:
            rows.append(self._episode_row(self.running[env]))
            metrics.write("train", self.step, rows[-1])
            self.episodes_done += 1
        if finished:
            self._start_episodes(finished)
        return rows

    def _episode_row(self, running: RunningEpisode) -> dict[str, Any]:
        losses = self.losses
        row = running.stats.row()
        row.update(
            step=self.step,
            critic_loss=losses["critic"] / losses["critic_n"] if losses["critic_n"] else math.nan,
            actor_loss=losses["actor"] / losses["actor_n"] if losses["actor_n"] else math.nan,
        )
        self.losses = {"critic": 0.0, "actor": 0.0, "critic_n": 0, "actor_n": 0}
        return row

    def _train_round(self) -> None:
        batch_size = self.cfg.agent.batch_size
        for _ in range(self.cfg.train.gradient_steps):
            batch = self.buffer.sample(batch_size)
            result = self.agent.update(batch)
            self.buffer.update_priorities(batch.indices, result.td_errors)
            self.record_update(
                result.critic_loss.item(), None if result.actor_loss is None else result.actor_loss.item()
            )

    def record_update(self, critic_loss: float, actor_loss: float | None) -> None:
        """Count an update and add its losses to the next episode row; a non-finite loss stops the run."""
        self.updates += 1
        if not math.isfinite(critic_loss) or (actor_loss is not None and not math.isfinite(actor_loss)):
            self._diverged(critic_loss, actor_loss)
        self.losses["critic"] += critic_loss
        self.losses["critic_n"] += 1
        if actor_loss is not None:
            self.losses["actor"] += actor_loss
            self.losses["actor_n"] += 1

    def _diverged(self, critic_loss: float, actor_loss: float | None) -> None:
        checkpoint = self.run_dir / CHECKPOINT_NAME
        kept = (
            f"the last good checkpoint {checkpoint} is kept"
            if checkpoint.exists()
            else "no checkpoint had been written yet"
        )
        raise TrainingDivergedError(
            f"non-finite loss at update {self.updates} (step {self.step}): critic {critic_loss}, actor {actor_loss}. "
            f"Training stopped; {kept}. Check rewards and observations for NaN/inf, or lower the learning rates "
            "(agent.actor_lr, agent.critic_lr), or turn on agent.grad_clip / agent.critic_loss = 'huber'"
        )

    # -- evaluation -------------------------------------------------------------------------
    def evaluate(
        self,
        episodes: int | None = None,
        seed: int | None = None,
        shield: Shield | None | bool = True,
        trajectories: list[dict[str, np.ndarray]] | None = None,
    ) -> tuple[list[dict[str, Any]], dict[str, float]]:
        """The deterministic policy on fixed seeds (default: the test seeds), in separate environments.

        ``shield=True`` applies the run's shield, ``False``/``None`` none, or a given one.
        """
        train = self.cfg.train
        episodes = episodes or train.eval_episodes
        rows = evaluate_policy(
            self.evaluation_envs(episodes),
            self.agent.act,
            history=self.history,
            episodes=episodes,
            eval_seed=train.eval_seed if seed is None else seed,
            rho_key=train.rho_key,
            shield=self.shield if shield is True else shield or None,
            trajectories=trajectories,
        )
        return rows, summarise(rows)

    def evaluation_envs(self, episodes: int | None = None) -> list[Any]:
        """The environments evaluations run in (made once, as many as train.n_envs, at most one per episode)."""
        if not self._eval_envs:
            count = max(1, min(self.n, episodes or self.cfg.train.eval_episodes))
            self._eval_envs = [make_env(self.cfg.env) for _ in range(count)]
        return self._eval_envs

    def _evaluate_and_log(self, metrics: MetricsLog, kind: str, seed: int) -> dict[str, float]:
        """Evaluate (with and, if the run has a shield, without it) and write one row of ``kind``."""
        _, summary = self.evaluate(seed=seed)
        row: dict[str, Any] = {"episode": self.episodes_done, "step": self.step, **summary}
        if self.shield is not None:
            _, honest = self.evaluate(seed=seed, shield=False)
            row.update({f"unshielded_{key}": value for key, value in honest.items()})
        metrics.write(kind, self.step, row)
        log.info(
            "%s at step %d: return %.1f ± %.1f, terminations %d (collisions %d, off-road %d)",
            kind,
            self.step,
            summary["return_mean"],
            summary["return_std"],
            summary["terminations"],
            summary["collisions"],
            summary["off_road"],
        )
        return row

    def _validate(self, metrics: MetricsLog) -> None:
        """Evaluate on the validation seeds and keep the policy if it is the best so far."""
        row = self._evaluate_and_log(metrics, "eval", self.cfg.train.validation_seed)
        self.validated_at = self.step
        policy = self.agent.policy_state()
        self.candidates.offer(self.step, row, policy)
        if row["return_mean"] > self.best_score:
            self.best_score = row["return_mean"]
            self.best_evaluation = row
            self._save_best(policy, row)

    def _save_best(self, policy: dict[str, Any], evaluation: dict[str, float]) -> None:
        save_checkpoint(
            self.run_dir,
            {
                "compatibility": self.compatibility(),
                "config": config_to_dict(self.cfg),
                **policy,
                "evaluation": evaluation,
            },
            name=BEST_NAME,
        )

    def _confirm(self, metrics: MetricsLog) -> None:
        """Score the kept candidates on the confirmation episodes; the best becomes ``best.pt``.

        Why: the single best of many validations overfits the validation episodes
        (:mod:`pomsrl.agents.selection`). Runs keeping one candidate skip this.
        """
        train = self.cfg.train

        def score(candidate: Candidate) -> dict[str, float]:
            self.agent.load_policy(candidate.policy)
            _, summary = self.evaluate(episodes=train.confirm_episodes, seed=train.confirm_seed)
            row = {"step": self.step, "candidate_step": candidate.step, "validation_return": candidate.score, **summary}
            metrics.write("confirm", self.step, row)
            log.info(
                "confirm policy of step %d (validation %.2f): return %.2f, "
                "terminations %d (collisions %d, off-road %d)",
                candidate.step,
                candidate.score,
                summary["return_mean"],
                summary["terminations"],
                summary["collisions"],
                summary["off_road"],
            )
            return summary

        chosen, confirmed_return = confirm(self.candidates.best, score)
        if confirmed_return is None:  # one candidate: best.pt holds it already
            return
        self.best_evaluation = {**chosen.validation, "confirm_return_mean": confirmed_return}
        self._save_best(chosen.policy, self.best_evaluation)

    def close(self) -> None:
        self.envs.close()
        for env in self._eval_envs:
            env.close()

    # -- checkpoints -------------------------------------------------------------------------
    checkpoint_name = CHECKPOINT_NAME
    """Where :meth:`checkpoint` writes: a run of a pack writes elsewhere first (:mod:`pomsrl.agents.pack`)."""

    def checkpoint(self) -> Path:
        return save_checkpoint(
            self.run_dir,
            {
                "compatibility": self.compatibility(),
                "config": config_to_dict(self.cfg),
                "agent": self.agent.state_dict(),
                "buffer": self.buffer.state_dict(),
                "noise": self.noise.state_dict(),
                "rng": {**global_rng_states(), "warmup": self.rng.bit_generator.state},
                "running": [episode.state() for episode in self.running],
                "states": self.states.copy(),
                "rolling": self.rolling.state(),
                "losses": dict(self.losses),
                "counters": {
                    "step": self.step,
                    "vector_steps": self.vector_steps,
                    "updates": self.updates,
                    "episodes_started": self.episodes_started,
                    "episodes_done": self.episodes_done,
                    "shield_interventions": self.shield_interventions,
                    "best_score": self.best_score,
                    "validated_at": self.validated_at,
                    "train_s": self.elapsed_s(),
                },
                "best_evaluation": self.best_evaluation,
                "candidates": self.candidates.state(),
            },
            name=self.checkpoint_name,
        )

    def restore(self, payload: dict[str, Any]) -> None:
        path = self.run_dir / CHECKPOINT_NAME
        require(path, payload, _CHECKPOINT_KEYS)
        require(path, payload["counters"], (*_COUNTER_KEYS, "best_score"), what="the counters of checkpoint")
        check_compatible(path, payload["compatibility"], self.compatibility())
        self.agent.load_state_dict(payload["agent"])
        self.buffer.load_state_dict(payload["buffer"])
        self.noise.load_state_dict(payload["noise"])
        rng = payload["rng"]
        set_global_rng_states(rng)
        self.rng.bit_generator.state = rng["warmup"]
        counters = payload["counters"]
        self.step = int(counters["step"])
        self.vector_steps = int(counters["vector_steps"])
        self.updates = int(counters["updates"])
        self.episodes_started = int(counters["episodes_started"])
        self.episodes_done = int(counters["episodes_done"])
        self.shield_interventions = int(counters["shield_interventions"])
        self.best_score = float(counters["best_score"])
        self.train_s = float(counters.get("train_s", 0.0))  # absent in checkpoints before 0.2.0's timing
        self._process_started = time.monotonic()
        self.best_evaluation = payload["best_evaluation"]
        # checkpoints from before confirmation kept neither: their latest validation is taken to be their best one's
        self.validated_at = int(counters.get("validated_at", self.best_evaluation.get("step", -1)))
        self.candidates.load(payload.get("candidates", []))
        self.losses = dict(payload["losses"])
        self.running = [RunningEpisode.from_state(state) for state in payload["running"]]
        for env, running in enumerate(self.running):
            self._replay(env, running, np.asarray(payload["states"][env]))
        self.states[:] = payload["states"]
        self.rolling.load(payload["rolling"])

    def _replay(self, env: int, running: RunningEpisode, expected: np.ndarray) -> None:
        """Bring environment ``env`` back into its running episode: reset from the seed, redo the actions."""
        single = self.envs.envs[env]
        state, _ = single.reset(seed=running.seed)
        for action in running.actions:
            state, *_ = single.step(self.scaler.to_env(action))
        if not np.array_equal(np.asarray(state, dtype=np.float32), expected):
            raise CheckpointError(
                f"resuming {self.run_dir}: replaying episode {running.episode} (seed {running.seed}, "
                f"{len(running.actions)} actions) in environment {env} gives another state than the checkpoint "
                f"recorded; env {self.env_id!r} is not deterministic given its seed and actions, so this run "
                "cannot be resumed exactly (start a new run folder)"
            )

    # -- the loop ------------------------------------------------------------------------------
    def advance(self, metrics: MetricsLog) -> list[dict[str, Any]]:
        """One vector step, then what is due: a round of updates, a validation, a checkpoint.

        Returns the metrics rows of the episodes that finished.
        """
        before = self.step
        observations = self.observations()
        policy_actions = None if self.warming_up else self.agent.act(observations)
        rows = self.collect(metrics, observations, policy_actions)
        if self.update_due():
            self._train_round()
        self.finish_step(metrics, before)
        return rows

    # The three parts of :meth:`advance`, for a loop that trains several runs in lockstep.
    def observations(self) -> np.ndarray:
        """s^h of every environment, (n, obs_dim): what the policy acts on in the next vector step."""
        if not self.running:
            self._start_episodes(list(range(self.n)))
        return self.rolling.stacked()

    def collect(
        self, metrics: MetricsLog, observations: np.ndarray, policy_actions: np.ndarray | None
    ) -> list[dict[str, Any]]:
        """The vector step from :meth:`observations` (with their mu(s^h), or None while warming up)
        and its transitions."""
        before = self.step
        rows = self._vector_step(metrics, observations, policy_actions)
        if before <= self.cfg.train.learning_starts < self.step and self.cfg.agent.input_norm == "warmup":
            # Once, as the warm-up ends (a resumed run past this point has them in its checkpoint).
            self.agent.set_input_statistics(*input_statistics(self.buffer.storage.written_states(), self.history))
        return rows

    def update_due(self) -> bool:
        """Whether a round of updates follows the vector step just made (SB3's train_freq schedule)."""
        train = self.cfg.train
        return self.step > train.learning_starts and self.vector_steps % train.train_freq == 0

    def finish_step(self, metrics: MetricsLog, before: int) -> bool:
        """What is due after the vector step that began at step ``before``: a validation, a checkpoint.

        Returns whether it wrote a checkpoint (a pack commits its members' together).
        """
        train = self.cfg.train
        if train.eval_every and self.step // train.eval_every > before // train.eval_every:
            self._validate(metrics)
        if self.step // train.checkpoint_every <= before // train.checkpoint_every:
            return False
        metrics.flush()
        self.checkpoint()
        return True

    def run(self, metrics: MetricsLog) -> TrainResult:
        """Train until train.total_steps, then choose the best policy and evaluate it on the test seeds."""
        train = self.cfg.train
        with TrainingProgress(train.total_steps, self.step, train.progress) as progress:
            while self.step < train.total_steps:
                before = self.step
                rows = self.advance(metrics)
                progress.advanced(self.step - before, rows, self.episodes_done)
        self.validate_last(metrics)
        self.checkpoint()
        return self.conclude(metrics)

    def validate_last(self, metrics: MetricsLog) -> None:
        """At the end of training: validate the final policy unless the last step already did."""
        if self.validated_at != self.step:
            self._validate(metrics)

    def conclude(self, metrics: MetricsLog) -> TrainResult:
        """After the final checkpoint: confirm the best candidates, test the chosen policy, record the cost."""
        self._confirm(metrics)
        test = self._test(metrics)
        metrics.flush()
        # apart from the metrics, which are deterministic per seed; a sweep reads its cost per run here
        write_timing(self.run_dir, self.elapsed_s(), self.step)
        return TrainResult(
            self.run_dir,
            self.episodes_done,
            self.step,
            self.updates,
            self.shield_interventions,
            self.best_evaluation,
            test,
            self.elapsed_s(),
        )

    def elapsed_s(self) -> float:
        """Wall time spent training this run so far, summed over every process that resumed it
        (a sweep's cost per run must not forget the part before a kill)."""
        return self.train_s + time.monotonic() - self._process_started

    def _test(self, metrics: MetricsLog) -> dict[str, float]:
        """The best policy on the held-out test seeds (the run's reported result)."""
        self.agent.load_policy(load_checkpoint(self.run_dir, BEST_NAME))
        return self._evaluate_and_log(metrics, "test", self.cfg.train.eval_seed)


class TrainingProgress:
    """The progress bar of a training loop: steps, episodes, the last return and rho, and how many
    episodes ended each way (on a task its own ends, e.g. ``pole_fell``, beside ``ok``).

    :param total: the steps to reach; ``initial`` those already done (a resumed run).
    """

    SHORT = {"collision": "coll", "off_road": "off", TIME_LIMIT: "ok"}
    """Shorter names of the car's outcome groups in the bar."""

    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        from tqdm import tqdm

        self.total = total
        self.done = min(initial, total)
        self.bar = tqdm(total=total, initial=self.done, unit="step", disable=not enabled, dynamic_ncols=True)
        self.counts: Counter[str] = Counter()

    def advanced(self, steps: int, rows: list[dict[str, Any]], episodes_done: int) -> None:
        """``steps`` more steps; ``rows`` the episodes that finished in them."""
        reached = min(self.done + steps, self.total)
        self.bar.update(reached - self.done)
        self.done = reached
        for row in rows:
            self.counts[outcome_group(row["ended_by"])] += 1
            ends = {self.SHORT.get(name, name): count for name, count in sorted(self.counts.items())}
            self.bar.set_postfix(ep=episodes_done, ret=f"{row['return']:.1f}", rho=f"{row['rho_mean']:.3g}", **ends)

    def __enter__(self) -> TrainingProgress:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.bar.close()


def _env_info(infos: dict[str, Any], env: int, rho_key: str) -> dict[str, Any]:
    """The info entries of one environment of a vector step that the loop reads."""
    info = {}
    for key in (rho_key, *_INFO_KEYS):
        if key in infos and infos[f"_{key}"][env]:
            info[key] = infos[key][env]
    return info


def train(cfg: RunConfig, run_dir: str | Path, shield: Shield | None = None) -> TrainResult:
    """Start a new run in ``run_dir`` (created; refused if it already holds a run, or if another
    process writes it: :func:`~pomsrl.folder_claim.claim_folder`)."""
    run_dir = Path(run_dir)
    with claim_folder(run_dir, TRAINING):
        return _train_new(cfg, run_dir, shield)


def _train_new(cfg: RunConfig, run_dir: Path, shield: Shield | None) -> TrainResult:
    if (run_dir / CONFIG_NAME).exists() or (run_dir / CHECKPOINT_NAME).exists():
        stopped = (
            ""
            if (run_dir / CHECKPOINT_NAME).exists()
            else (" (stopped before its first checkpoint: --resume starts it again from step 0 with its config)")
        )
        raise AgentConfigError(
            f"run folder {run_dir} already holds a run{stopped}; continue it with resume (--resume {run_dir}) "
            f"or choose a new output folder"
        )
    with _naming_the_folder(run_dir):
        (run_dir / CONFIG_NAME).write_text(tomli_w.dumps(config_to_dict(cfg)))
        return _train_from_start(cfg, run_dir, shield)


def _train_from_start(cfg: RunConfig, run_dir: Path, shield: Shield | None) -> TrainResult:
    trainer = Trainer(cfg, run_dir, shield)
    metrics = MetricsLog(run_dir)
    try:
        return trainer.run(metrics)
    finally:
        metrics.close()
        trainer.close()


@contextmanager
def _naming_the_folder(run_dir: Path) -> Iterator[None]:
    """Give a full disk's error (a write call's ENOSPC or EFBIG carries no file name) the run
    folder's name, so the command line says where and why in one line instead of a traceback."""
    try:
        yield
    except OSError as error:
        if error.filename is None and error.errno in _FULL:
            raise OSError(error.errno, error.strerror, str(run_dir)) from error
        raise


def load_run_config(run_dir: Path) -> RunConfig:
    """The resolved configuration a run folder was started with."""
    path = run_dir / CONFIG_NAME
    if not path.is_file():
        raise CheckpointError(f"{run_dir} is not a run folder: {CONFIG_NAME} is missing")
    try:
        values = tomllib.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise CheckpointError(
            f"{path} is corrupt ({error}); it is the config this run was started with: restore it, or start a "
            "new run folder"
        ) from None
    try:
        return config_from_dict(values)
    except AgentConfigError as error:
        raise CheckpointError(f"{path} is not a usable run config: {error}") from None


def resume(run_dir: str | Path, shield: Shield | None = None) -> TrainResult:
    """Continue the run in ``run_dir`` from its last checkpoint; one stopped before its first
    checkpoint starts again from step 0 (see the module's docstring). Refused while another
    process writes the folder (:func:`~pomsrl.folder_claim.claim_folder`)."""
    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    with claim_folder(run_dir, TRAINING):
        return _resume_claimed(cfg, run_dir, shield)


def _resume_claimed(cfg: RunConfig, run_dir: Path, shield: Shield | None) -> TrainResult:
    if not (run_dir / CHECKPOINT_NAME).exists():
        restart_in_place(run_dir)
        with _naming_the_folder(run_dir):
            return _train_from_start(cfg, run_dir, shield)
    payload = load_checkpoint(run_dir)
    trainer = Trainer(cfg, run_dir, shield)
    try:
        trainer.restore(payload)
        log.info("resuming %s at step %d (%d episodes done)", run_dir, trainer.step, trainer.episodes_done)
        metrics = MetricsLog(run_dir, keep_until=trainer.step)
        try:
            with _naming_the_folder(run_dir):
                return trainer.run(metrics)
        finally:
            metrics.close()
    finally:
        trainer.close()


def restart_in_place(run_dir: Path) -> None:
    """Clear what a run stopped before its first checkpoint wrote, keeping its config.toml."""
    removed = []
    for path in sorted(run_dir.iterdir()):
        ours = path.name in RUN_OUTPUTS or path.name.startswith((".checkpoint-", "checkpoint.next-"))
        if not ours:
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
        removed.append(path.name)
    log.warning(
        "%s holds no checkpoint (the run was stopped before its first one): starting it again from step 0 with its "
        "config%s",
        run_dir,
        f"; removed what the stopped run wrote ({', '.join(removed)})" if removed else "",
    )


def load_agent(run_dir: str | Path, which: str = "best") -> Trainer:
    """A Trainer with the run's ``best`` (default) or ``last`` policy loaded, for evaluation."""
    run_dir = Path(run_dir)
    trainer = Trainer(load_run_config(run_dir), run_dir)
    try:
        if which == "best" and (run_dir / BEST_NAME).exists():
            payload = load_checkpoint(run_dir, BEST_NAME)
            require(run_dir / BEST_NAME, payload, ("compatibility", "actor"))
            check_compatible(run_dir / BEST_NAME, payload["compatibility"], trainer.compatibility())
            trainer.agent.load_policy(payload)
        else:
            payload = load_checkpoint(run_dir)
            require(run_dir / CHECKPOINT_NAME, payload, ("compatibility", "agent"))
            check_compatible(run_dir / CHECKPOINT_NAME, payload["compatibility"], trainer.compatibility())
            trainer.agent.load_state_dict(payload["agent"])
    except BaseException:
        trainer.close()
        raise
    return trainer


__all__ = ["TrainResult", "Trainer", "train", "resume", "restart_in_place", "load_agent", "load_run_config"]
