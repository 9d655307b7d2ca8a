"""The robustness-prioritised replay (RPER) as a Stable-Baselines3 replay buffer.

``TD3(..., replay_buffer_class=RobustnessPrioritizedReplayBuffer)``, then
``model.replay_buffer.attach(model)``. Each stored transition keeps the robustness the env
reported (``info["rho"]``, e.g. from :class:`~pomsrl.integrations.wrappers.RobustnessMonitor`)
and gets the paper's score s_i = k1 |delta_i| + k2 R_i + k3 rho_i (eq. 10, each term a z-score
over the stored transitions: :class:`~pomsrl.agents.replay.robustness_score.RobustnessScore`);
transitions are drawn by rank of that score, P(i) ∝ (1/rank(i))^alpha, the rank-based
prioritisation of Schaul et al. (2016) that pomsrl's own ``rper`` buffer uses.

Two things differ from pomsrl's own learner, because an SB3 algorithm neither hands its TD
errors to its buffer nor weighs its loss per sample:

- **TD errors** are computed by the buffer itself, for the batch it returns, with the model's
  current networks (the values the update is about to use, without the target-policy noise):
  delta = r + gamma (1 - done) min_j Q'_j(s', pi'(s')) - Q_1(s, a). This reads the model's
  ``actor_target``, ``critic_target``, ``critic`` and ``gamma``: TD3 and DDPG (SB3's DDPG is a
  TD3). One more forward pass of the critics per update.
- **The importance-sampling correction** w_i = (n P(i))^-beta cannot enter SB3's loss; it is
  folded into the sampling instead: drawing i with Q(i) ∝ P(i) w_i ∝ P(i)^(1 - beta), unweighted,
  gives the expected gradient of drawing with P and weighing by w, up to a constant factor (which
  Adam's step does not see). beta anneals from ``beta0`` to 1 over ``beta_steps`` draws, so late
  in training the draws become uniform, as the weighted scheme's effective distribution does.

The order by score is recomputed every ``resort_every`` draws (with the score statistics and beta);
transitions stored since then rank first (a never-replayed transition scores +inf, as in
pomsrl's buffer), so a new transition is replayed soon.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize

from pomsrl.agents.replay.robustness_score import RobustnessScore


class RobustnessPrioritizedReplayBuffer(ReplayBuffer):
    """RPER for SB3's TD3 and DDPG (see the module docstring); pass its own settings with
    ``replay_buffer_kwargs``.

    :param k1, k2, k3: weights of |delta|, the normalised reward and rho in the score (eq. 10).
    :param alpha: how strongly the rank decides (0: uniform).
    :param beta0: the importance correction's start; it reaches 1 after ``beta_steps`` draws.
    :param resort_every: draws between two re-sorts of the order (and of the score statistics).
    :param rho_key: the info key the robustness is read from.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        *,
        k1: float = 1.0,
        k2: float = 1.0,
        k3: float = 1.0,
        alpha: float = 0.6,
        beta0: float = 0.4,
        beta_steps: int = 100_000,
        resort_every: int = 100,
        rho_key: str = "rho",
    ) -> None:
        if optimize_memory_usage:
            raise ValueError("RobustnessPrioritizedReplayBuffer keeps next observations: optimize_memory_usage=False")
        if alpha < 0 or not 0 <= beta0 <= 1 or beta_steps < 1 or resort_every < 1:
            raise ValueError(
                f"need alpha >= 0, 0 <= beta0 <= 1, beta_steps >= 1, resort_every >= 1; "
                f"got {alpha}, {beta0}, {beta_steps}, {resort_every}"
            )
        super().__init__(
            buffer_size, observation_space, action_space, device, n_envs, False, handle_timeout_termination
        )
        self.score = RobustnessScore(k1, k2, k3)
        self.alpha, self.beta0, self.beta_steps = alpha, beta0, beta_steps
        self.resort_every, self.rho_key = resort_every, rho_key
        self.rho = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        self.td_abs = np.full((self.buffer_size, self.n_envs), np.inf)
        self.draws = 0
        self.model: Any = None
        self._sorted = np.zeros(0, dtype=np.int64)  # flat indices (slot * n_envs + env), best score first
        self._fresh = np.zeros(self.buffer_size * self.n_envs, dtype=bool)  # stored since the last sort
        self._exponent = alpha * (1.0 - beta0)
        self._cumulative = np.zeros(0)

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without the model (``model.save_replay_buffer``): a loaded buffer is attached again."""
        return {**self.__dict__, "model": None}

    def attach(self, model: Any) -> None:
        """The model whose networks give the TD errors (its ``replay_buffer`` is this buffer)."""
        for name in ("actor_target", "critic_target", "critic", "gamma"):
            if not hasattr(model, name):
                raise TypeError(
                    f"RobustnessPrioritizedReplayBuffer computes TD errors with a TD3/DDPG model's networks; "
                    f"{type(model).__name__} has no {name}"
                )
        self.model = model

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        try:
            self.rho[self.pos] = [info[self.rho_key] for info in infos]
        except KeyError:
            raise KeyError(
                f"RPER reads the robustness from info[{self.rho_key!r}], which the env does not report: "
                "wrap it in pomsrl.integrations.RobustnessMonitor (or set rho_key)"
            ) from None
        self.td_abs[self.pos] = np.inf
        self._fresh[self.pos * self.n_envs : (self.pos + 1) * self.n_envs] = True
        super().add(obs, next_obs, action, reward, done, infos)

    @property
    def beta(self) -> float:
        """The importance correction of the next draw."""
        return min(1.0, self.beta0 + (1.0 - self.beta0) * self.draws / self.beta_steps)

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> ReplayBufferSamples:
        if self.model is None:
            raise RuntimeError("RPER buffer: call model.replay_buffer.attach(model) before model.learn()")
        if self.draws % self.resort_every == 0:
            self._resort()
        order = self._order()
        cumulative = self._rank_cumulative(len(order))
        # numpy's global generator, as SB3's own buffers draw (its set_random_seed seeds it)
        ranks = np.searchsorted(cumulative, np.random.uniform(0.0, cumulative[-1], batch_size), side="right")
        flat = order[np.minimum(ranks, len(order) - 1)]
        slots, envs = np.divmod(flat, self.n_envs)
        samples = self._samples(slots, envs, env)
        self.td_abs[slots, envs] = np.abs(self.td_errors(samples))
        self.draws += 1
        return samples

    def td_errors(self, samples: ReplayBufferSamples) -> np.ndarray:
        """delta of each sample under the attached model's current networks (no target noise)."""
        model = self.model
        with th.no_grad():
            next_actions = model.actor_target(samples.next_observations)
            next_q = th.min(th.cat(model.critic_target(samples.next_observations, next_actions), dim=1), dim=1).values
            target = samples.rewards.flatten() + (1.0 - samples.dones.flatten()) * model.gamma * next_q
            current = model.critic.q1_forward(samples.observations, samples.actions).flatten()
        return (target - current).cpu().numpy()

    def _stored(self) -> int:
        return (self.buffer_size if self.full else self.pos) * self.n_envs

    def _resort(self) -> None:
        """Score statistics and the order over the stored transitions; none is fresh after it."""
        n = self._stored()
        td, rewards, rho = (a.reshape(-1)[:n] for a in (self.td_abs, self.rewards, self.rho))
        self.score.refresh(td, rewards, rho)
        self._sorted = np.argsort(-self.score(td, rewards, rho), kind="stable")
        self._fresh[:] = False
        self._exponent = self.alpha * (1.0 - self.beta)  # the importance correction folded in
        self._cumulative = np.zeros(0)

    def _rank_cumulative(self, n: int) -> np.ndarray:
        """Cumulative draw weights of ranks 1..n, (1/rank)^(alpha (1 - beta)) at the last sort
        (one power per rank and sort, not per draw: a draw from 10^6 transitions stays cheap)."""
        if len(self._cumulative) < n:
            size = min(self.buffer_size * self.n_envs, max(n, 2 * len(self._cumulative), 1024))
            self._cumulative = np.cumsum(np.arange(1, size + 1, dtype=np.float64) ** -self._exponent)
        return self._cumulative[:n]

    def _order(self) -> np.ndarray:
        """Transitions stored since the last sort first (in reverse slot order), then the sorted ones."""
        fresh = np.flatnonzero(self._fresh[: self._stored()])[::-1]
        return np.concatenate([fresh, self._sorted[~self._fresh[self._sorted]]])

    def _samples(self, slots: np.ndarray, envs: np.ndarray, env: VecNormalize | None) -> ReplayBufferSamples:
        dones = self.dones[slots, envs] * (1 - self.timeouts[slots, envs])
        data = (
            self._normalize_obs(self.observations[slots, envs, :], env),
            self.actions[slots, envs, :],
            self._normalize_obs(self.next_observations[slots, envs, :], env),
            dones.reshape(-1, 1),
            self._normalize_reward(self.rewards[slots, envs].reshape(-1, 1), env),
        )
        return ReplayBufferSamples(*tuple(map(self.to_torch, data)))
