"""Gymnasium wrappers that add POM-SRL's monitor, shaping and h-history to any environment.

They wrap an environment as a user has it (a gymnasium classic, fmugym, one of our tasks) and
change nothing else about it, so any learner that trains on Gymnasium environments trains with
the monitor's guidance:

.. code-block:: python

    env = RobustnessMonitor(env, "historically[0, 0.2](scale[2.4](x < 2.4) and scale[2.4](x > -2.4))",
                            signals={"x": 0}, dt=0.02, eta=1.0)
    env = HistoryObservation(env, h=env.spec_horizon_steps + 1)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from pomsrl.agents.history import RollingHistory
from pomsrl.monitor import DerivedSignal, OnlineMonitor, expression_signal, parse
from pomsrl.monitor.errors import SignalError


class RobustnessMonitor(gym.Wrapper):
    """The online monitor of ``spec`` on the env's signals: ``info["rho"]`` and reward shaping.

    :param spec: a pSTL formula over the names in ``signals`` and ``derived`` (docs/pstl.md).
    :param signals: where each signal the spec reads comes from: an int is an index into the
        (flattened) observation, a string a key of ``info`` (or of ``info["signals"]``, where the
        environments of pomsrl put theirs).
    :param dt: the environment's step in seconds (the spec's time bounds are multiples of it).
    :param eta: shaping weight: the reward becomes r + eta * rho (0: unchanged, rho only reported);
        the environment's own reward stays in ``info["reward_env"]``.
    :param derived: derived signals, each ``"name = expression"`` of the signals or a
        :class:`~pomsrl.monitor.DerivedSignal` (computed by code, e.g. a task's ``provided_signals``).
    :param rho_key: the info key rho is written to (pomsrl's learners read ``"rho"``).
    """

    def __init__(
        self,
        env: gym.Env,
        spec: str,
        signals: Mapping[str, int | str],
        dt: float,
        *,
        eta: float = 0.0,
        derived: Sequence[str | DerivedSignal] = (),
        rho_key: str = "rho",
    ) -> None:
        super().__init__(env)
        formula = parse(spec)
        made = [expression_signal(item) if isinstance(item, str) else item for item in derived]
        unknown = sorted(set(formula.signals) - set(signals) - {signal.name for signal in made})
        if unknown:
            raise SignalError(
                f"the spec reads {', '.join(unknown)}, which signals= does not say where to find: map each "
                "to an observation index (int) or an info key (str)"
            )
        if not math.isfinite(eta):
            raise ValueError(f"eta must be a finite number, got {eta!r}")
        self.monitor = OnlineMonitor(formula, dt, derived=made)
        self.spec_horizon_steps = formula.horizon_steps(dt)
        """The spec's horizon in steps: the h-history of the h-MDP holds this many past states + 1."""
        self.sources = dict(signals)
        self.eta = float(eta)
        self.rho_key = rho_key

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        observation, info = self.env.reset(seed=seed, options=options)
        self.monitor.reset()
        info[self.rho_key] = self.monitor.update(self._sample(observation, info))
        return observation, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        rho = self.monitor.update(self._sample(observation, info))
        info[self.rho_key] = rho
        info["reward_env"] = float(reward)
        shaped = float(reward) + self.eta * rho if self.eta and math.isfinite(rho) else float(reward)
        return observation, shaped, terminated, truncated, info

    def _sample(self, observation: Any, info: Mapping[str, Any]) -> dict[str, float]:
        flat = np.asarray(observation, dtype=np.float64).reshape(-1)
        nested = info.get("signals", {})
        sample = {}
        for name, source in self.sources.items():
            if isinstance(source, int):
                sample[name] = float(flat[source])
            elif source in info:
                sample[name] = float(info[source])
            elif source in nested:
                sample[name] = float(nested[source])
            else:
                raise SignalError(
                    f"signal {name!r} comes from info[{source!r}], which this step's info does not have "
                    f"(its keys: {', '.join(sorted(info)) or 'none'})"
                )
        return sample


class HistoryObservation(gym.ObservationWrapper):
    """The last ``h`` observations, oldest first, flattened into one (the paper's h-MDP state).

    An episode's first observation is repeated to fill the history, as pomsrl's own learners do
    (:mod:`pomsrl.agents.history`).
    """

    def __init__(self, env: gym.Env, h: int) -> None:
        super().__init__(env)
        if h < 1:
            raise ValueError(f"the history needs h >= 1 observations, got {h}")
        space = env.observation_space
        if not isinstance(space, gym.spaces.Box):
            raise TypeError(f"HistoryObservation stacks Box observations, got {space}")
        self.h = h
        self._history = RollingHistory(space.shape, h)
        self.observation_space = gym.spaces.Box(
            np.tile(space.low.reshape(-1), h), np.tile(space.high.reshape(-1), h), dtype=np.float32
        )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        observation, info = self.env.reset(seed=seed, options=options)
        self._history.reset(0, np.asarray(observation, dtype=np.float32))
        return self._history.stacked()[0], info

    def observation(self, observation: Any) -> np.ndarray:
        self._history.push(np.asarray(observation, dtype=np.float32)[None])
        return self._history.stacked()[0]
