"""The training loop: episodes of acting, storing and updating, with checkpoints and resume.

A run folder holds ``config.toml`` (the resolved configuration), ``checkpoint.pt`` (written
atomically every ``train.checkpoint_every`` episodes and at the end), ``metrics.jsonl``,
``train.csv``, ``eval.csv`` and ``tensorboard/``. Checkpoints are taken between episodes, so
``resume(run_dir)`` after a kill -9 loses at most the episodes since the last checkpoint (just
the one in progress with checkpoint_every = 1, the default) and then continues exactly as the
uninterrupted run would have: networks, optimisers, replay (with priorities), noise, every
random generator and the counters are restored, and episode i always resets the environment
with the seed derived from (seed, i).
"""

from __future__ import annotations

import logging
import math
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from pomsrl.agents.checkpoint import CHECKPOINT_NAME, check_compatible, load_checkpoint, save_checkpoint
from pomsrl.agents.config import RunConfig, config_from_dict, config_to_dict
from pomsrl.agents.ddpg import DDPG
from pomsrl.agents.episode import EpisodeStats, read_rho
from pomsrl.agents.errors import AgentConfigError, CheckpointError, TrainingDivergedError
from pomsrl.agents.evaluation import evaluate_policy, summarise
from pomsrl.agents.gym_setup import ActionScaler, make_env
from pomsrl.agents.history import RollingHistory, resolve_history
from pomsrl.agents.metrics import MetricsLog
from pomsrl.agents.noise import NOISES
from pomsrl.agents.replay import make_buffer
from pomsrl.agents.seeding import (
    component_seed,
    global_rng_states,
    set_global_rng_states,
    set_random_seed,
    train_episode_seed,
)
from pomsrl.agents.shield import Shield, make_shield, shielded

log = logging.getLogger(__name__)

CONFIG_NAME = "config.toml"


@dataclass
class TrainResult:
    """Where a run ended and how its last evaluation went."""

    run_dir: Path
    episodes: int
    steps: int
    updates: int
    shield_interventions: int
    evaluation: dict[str, float]


class Trainer:
    """Everything of one run: env, agent, buffer, noise, generators and counters.

    :param cfg: the resolved configuration.
    :param run_dir: the run folder (must exist).
    :param shield: optional safety shield, see :mod:`pomsrl.agents.shield`.
    """

    def __init__(self, cfg: RunConfig, run_dir: Path, shield: Shield | None = None) -> None:
        self.cfg = cfg
        self.run_dir = run_dir
        set_random_seed(cfg.seed)
        self.env = make_env(cfg.env)
        self.shield = shield or make_shield(cfg.train.shield, self.env)
        self.env_id = cfg.env.id
        self.history = resolve_history(cfg.agent.history, self.env)
        state_shape = self.env.observation_space.shape
        action_dim = int(np.prod(self.env.action_space.shape))
        h = self.history
        self.obs_dim = h * int(np.prod(state_shape))
        self.action_dim = action_dim
        self.scaler = ActionScaler(self.env.action_space)
        self.rolling = RollingHistory(state_shape, h)
        self.agent = DDPG(self.obs_dim, action_dim, cfg.agent)
        updates_planned = max(1, (cfg.train.total_steps - cfg.train.learning_starts) * cfg.train.updates_per_step)
        self.buffer = make_buffer(
            cfg.replay, state_shape, action_dim, h, component_seed(cfg.seed, "replay"), updates_planned
        )
        noise_cls = NOISES[cfg.agent.noise]
        noise_kwargs = {"theta": cfg.agent.ou_theta, "dt": cfg.agent.ou_dt} if cfg.agent.noise == "ou" else {}
        self.noise = noise_cls(action_dim, cfg.agent.noise_std, component_seed(cfg.seed, "noise"), **noise_kwargs)
        self.rng = np.random.default_rng(component_seed(cfg.seed, "warmup"))
        self.episode = 0
        self.step = 0
        self.updates = 0
        self.shield_interventions = 0
        self.last_evaluation: dict[str, float] = {}

    # -- identity of a run, for refusing incompatible checkpoints ---------------------------
    def compatibility(self) -> dict[str, Any]:
        cfg = self.cfg
        return {
            "algo": cfg.algo,
            "env_id": cfg.env.id,
            "observation_shape": list(self.env.observation_space.shape),
            "action_dim": self.action_dim,
            "history": self.history,
            "actor_hidden": list(cfg.agent.actor_hidden),
            "critic_hidden": list(cfg.agent.critic_hidden),
            "replay_kind": cfg.replay.kind,
            "replay_priority": cfg.replay.priority if cfg.replay.kind == "rper" else None,
            "replay_capacity": cfg.replay.capacity,
            "noise": cfg.agent.noise,
        }

    # -- one training episode -------------------------------------------------------------
    def run_episode(self) -> dict[str, Any]:
        """Act, store and update for one episode; returns its metrics row."""
        cfg, agent, buffer = self.cfg, self.agent, self.buffer
        train, eta = cfg.train, cfg.eta
        batch_size = cfg.agent.batch_size
        stats = EpisodeStats(episode=self.episode)
        critic_loss_sum = actor_loss_sum = 0.0
        episode_updates = 0
        started = time.perf_counter()

        state, _ = self.env.reset(seed=train_episode_seed(cfg.seed, self.episode))
        obs = self.rolling.reset(state)
        self.noise.reset()
        while True:
            if self.step < train.learning_starts:
                proposal = self.rng.uniform(-1.0, 1.0, self.action_dim).astype(np.float32)
            else:
                proposal = np.clip(agent.act(obs) + self.noise(), -1.0, 1.0).astype(np.float32)
            action, intervened = shielded(self.shield, obs, proposal)
            next_state, reward, terminated, truncated, info = self.env.step(self.scaler.to_env(action))
            rho = read_rho(info, train.rho_key, cfg.needs_rho, self.env_id)
            stored_rho = 0.0 if rho is None else rho  # a step without robustness counts as 0
            learned_reward = reward + eta * stored_rho if eta else reward
            buffer.add(state, action, learned_reward, next_state, terminated, truncated, stored_rho)
            stats.record(reward, rho, info, intervened)
            obs = self.rolling.push(next_state)
            state = next_state
            self.step += 1

            if self.step > train.learning_starts:
                for _ in range(train.updates_per_step):
                    batch = buffer.sample(batch_size)
                    result = agent.update(batch)
                    buffer.update_priorities(batch.indices, result.td_errors)
                    critic_loss, actor_loss = result.critic_loss.item(), result.actor_loss.item()
                    self.updates += 1
                    if not (math.isfinite(critic_loss) and math.isfinite(actor_loss)):
                        self._diverged(critic_loss, actor_loss)
                    critic_loss_sum += critic_loss
                    actor_loss_sum += actor_loss
                    episode_updates += 1
            if terminated or truncated:
                break

        self.shield_interventions += stats.shield_interventions
        self.episode += 1
        elapsed = time.perf_counter() - started
        row = stats.row()
        row.update(
            step=self.step,
            critic_loss=critic_loss_sum / episode_updates if episode_updates else math.nan,
            actor_loss=actor_loss_sum / episode_updates if episode_updates else math.nan,
            steps_per_s=stats.length / elapsed if elapsed > 0 else math.nan,
        )
        return row

    def _diverged(self, critic_loss: float, actor_loss: float) -> None:
        checkpoint = self.run_dir / CHECKPOINT_NAME
        kept = (
            f"the last good checkpoint {checkpoint} is kept"
            if checkpoint.exists()
            else "no checkpoint had been written yet"
        )
        raise TrainingDivergedError(
            f"non-finite loss at update {self.updates} (episode {self.episode}, step {self.step}): "
            f"critic {critic_loss}, actor {actor_loss}. Training stopped; {kept}. Check rewards and "
            f"observations for NaN/inf, or lower the learning rates (agent.actor_lr, agent.critic_lr)"
        )

    # -- evaluation -------------------------------------------------------------------------
    def evaluate(
        self, episodes: int | None = None, trajectories: list[dict[str, np.ndarray]] | None = None
    ) -> tuple[list[dict[str, Any]], dict[str, float]]:
        """Deterministic policy on the fixed evaluation seeds, in a separate env instance."""
        env = make_env(self.cfg.env)
        try:
            rows = evaluate_policy(
                env,
                self.agent.act,
                history=self.history,
                episodes=episodes or self.cfg.train.eval_episodes,
                eval_seed=self.cfg.train.eval_seed,
                rho_key=self.cfg.train.rho_key,
                shield=self.shield,
                trajectories=trajectories,
            )
        finally:
            env.close()
        return rows, summarise(rows)

    # -- checkpoints -------------------------------------------------------------------------
    def checkpoint(self) -> Path:
        env_rng = getattr(self.env.unwrapped, "_np_random", None)
        return save_checkpoint(
            self.run_dir,
            {
                "compatibility": self.compatibility(),
                "config": config_to_dict(self.cfg),
                "agent": self.agent.state_dict(),
                "buffer": self.buffer.state_dict(),
                "noise": self.noise.state_dict(),
                "rng": {
                    **global_rng_states(),
                    "warmup": self.rng.bit_generator.state,
                    "env": None if env_rng is None else env_rng.bit_generator.state,
                },
                "counters": {
                    "episode": self.episode,
                    "step": self.step,
                    "updates": self.updates,
                    "shield_interventions": self.shield_interventions,
                },
                "last_evaluation": self.last_evaluation,
            },
        )

    def restore(self, payload: dict[str, Any]) -> None:
        check_compatible(self.run_dir / CHECKPOINT_NAME, payload["compatibility"], self.compatibility())
        self.agent.load_state_dict(payload["agent"])
        self.buffer.load_state_dict(payload["buffer"])
        self.noise.load_state_dict(payload["noise"])
        rng = payload["rng"]
        set_global_rng_states(rng)
        self.rng.bit_generator.state = rng["warmup"]
        if rng["env"] is not None:
            self.env.reset(seed=0)  # creates the env's generator, then its state is replaced
            self.env.unwrapped.np_random.bit_generator.state = rng["env"]
        counters = payload["counters"]
        self.episode = counters["episode"]
        self.step = counters["step"]
        self.updates = counters["updates"]
        self.shield_interventions = counters["shield_interventions"]
        self.last_evaluation = payload["last_evaluation"]

    # -- the loop ------------------------------------------------------------------------------
    def run(self, metrics: MetricsLog) -> TrainResult:
        """Train until train.total_steps, then evaluate and write the final checkpoint."""
        from tqdm import tqdm

        train = self.cfg.train
        bar = tqdm(
            total=train.total_steps,
            initial=min(self.step, train.total_steps),
            unit="step",
            disable=not train.progress,
            dynamic_ncols=True,
        )
        try:
            while self.step < train.total_steps:
                row = self.run_episode()
                metrics.write("train", self.step, row)
                bar.update(min(row["length"], train.total_steps - bar.n))
                bar.set_postfix(
                    ep=self.episode,
                    ret=f"{row['return']:.1f}",
                    rho=f"{row['rho_mean']:.3g}",
                    coll=row["collisions"],
                    sps=f"{row['steps_per_s']:.0f}",
                )
                if train.eval_every and self.episode % train.eval_every == 0:
                    self._evaluate_and_log(metrics)
                if self.episode % train.checkpoint_every == 0:
                    metrics.flush()
                    self.checkpoint()
        finally:
            bar.close()
        if self.last_evaluation.get("episode") != self.episode - 1:
            self._evaluate_and_log(metrics)
        self.checkpoint()
        metrics.flush()
        return TrainResult(
            self.run_dir, self.episode, self.step, self.updates, self.shield_interventions, self.last_evaluation
        )

    def _evaluate_and_log(self, metrics: MetricsLog) -> None:
        _, summary = self.evaluate()
        self.last_evaluation = {"episode": self.episode - 1, "step": self.step, **summary}
        metrics.write("eval", self.step, self.last_evaluation)
        log.info(
            "evaluation after %d episodes: return %.1f ± %.1f",
            self.episode,
            summary["return_mean"],
            summary["return_std"],
        )


def train(cfg: RunConfig, run_dir: str | Path, shield: Shield | None = None) -> TrainResult:
    """Start a new run in ``run_dir`` (created; refused if it already holds a run)."""
    run_dir = Path(run_dir)
    if (run_dir / CONFIG_NAME).exists() or (run_dir / CHECKPOINT_NAME).exists():
        raise AgentConfigError(
            f"run folder {run_dir} already holds a run; continue it with resume (--resume {run_dir}) "
            f"or choose a new output folder"
        )
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / CONFIG_NAME).write_text(tomli_w.dumps(config_to_dict(cfg)))
    trainer = Trainer(cfg, run_dir, shield)
    metrics = MetricsLog(run_dir)
    try:
        return trainer.run(metrics)
    finally:
        metrics.close()
        trainer.env.close()


def load_run_config(run_dir: Path) -> RunConfig:
    """The resolved configuration a run folder was started with."""
    path = run_dir / CONFIG_NAME
    if not path.is_file():
        raise CheckpointError(f"{run_dir} is not a run folder: {CONFIG_NAME} is missing")
    return config_from_dict(tomllib.loads(path.read_text()))


def resume(run_dir: str | Path, shield: Shield | None = None) -> TrainResult:
    """Continue the run in ``run_dir`` from its last checkpoint."""
    run_dir = Path(run_dir)
    cfg = load_run_config(run_dir)
    payload = load_checkpoint(run_dir)
    trainer = Trainer(cfg, run_dir, shield)
    trainer.restore(payload)
    log.info("resuming %s at episode %d, step %d", run_dir, trainer.episode, trainer.step)
    metrics = MetricsLog(run_dir, keep_until=(trainer.episode, trainer.step))
    try:
        return trainer.run(metrics)
    finally:
        metrics.close()
        trainer.env.close()


def load_agent(run_dir: str | Path) -> tuple[Trainer, dict[str, Any]]:
    """A Trainer with the checkpoint's networks loaded (for evaluation), and the checkpoint."""
    run_dir = Path(run_dir)
    trainer = Trainer(load_run_config(run_dir), run_dir)
    payload = load_checkpoint(run_dir)
    check_compatible(run_dir / CHECKPOINT_NAME, payload["compatibility"], trainer.compatibility())
    trainer.agent.load_state_dict(payload["agent"])
    return trainer, payload


__all__ = ["TrainResult", "Trainer", "train", "resume", "load_agent", "load_run_config"]
