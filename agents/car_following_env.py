"""The car-following Gymnasium environment: FMU co-simulation + online pSTL monitor.

One ``step(action)``: the normalised action in [-1, 1]^n is scaled onto the scenario's action
ranges, the co-simulation advances one communication step, the monitor turns the new signals
into the robustness rho of the safety spec, and the reward is the paper's
``R = R_v + R_l + R_c`` (:mod:`agents.rewards`), shaped as ``r* = R + eta * rho``.

Observation (h-MDP, DESIGN.md): the last ``h`` states, oldest first, flattened; each state is
:data:`FEATURES` (gaps, speeds, acceleration, lateral offset, heading) divided by fixed scales
and clipped to [-10, 10]. ``h`` defaults to the spec's horizon in steps + 1 (41 for the
default spec at dt = 0.1 s). At an episode start the missing past repeats the first state
(:class:`agents.history.RollingHistory`, the same rule the replay buffer uses). Training with
``history = 1`` here and the history in the agent stores each state once (memory); the
stacks are identical either way.

Episodes terminate on collision (a termination condition whose name starts with
``collision``, reported as ``info["collision"]``), on leaving the road (both crashes, so both
earn the crash penalty R_c), or when an FMU fails (``info["fmu_error"]``), and are
truncated at the scenario's stop time. ``reset(seed=...)`` draws every random start value
(front profile seed, start gaps, sensor noise seed) from that seed alone.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.backends import InProcessBackend, SimulationBackend
from agents.history import RollingHistory
from agents.rewards import RewardConfig, car_following_reward
from cosim.errors import FMUStepError, ScenarioError
from cosim.master import CoSimulation
from cosim.scenario import load_scenario
from monitor import DEFAULT_SPEC, OnlineMonitor
from pomsrl.transport.errors import MonitorUnavailable

logger = logging.getLogger(__name__)

DEFAULT_SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "car_following.toml"

FEATURES: tuple[tuple[str, float], ...] = (
    ("d_f", 100.0),
    ("d_b", 100.0),
    ("v", 40.0),
    ("v_f", 40.0),
    ("v_b", 40.0),
    ("a", 8.0),
    ("lat_offset", 1.75),
    ("psi", 0.5),
)
"""Signals of one state and the scale each is divided by (m, m/s, m/s2, rad)."""

TRUE_SPEED, TRUE_LATERAL = "v_true", "lat_offset"
"""Signals the reward reads: the ego's true speed and lateral offset, not the measured ones."""

OBSERVATION_CLIP = 10.0


@dataclass(frozen=True)
class CarFollowingConfig:
    """Everything that defines the environment; saved with every run."""

    scenario: str = str(DEFAULT_SCENARIO)
    """Scenario TOML (FMUs, wiring, signals)."""
    spec: str = DEFAULT_SPEC
    """Safety specification in pSTL."""
    safe_distance: str = "derived"
    """``derived`` (CasADi derivation) or ``paper`` (the printed formulas)."""
    safe_distance_params: Mapping[str, float] = field(default_factory=dict)
    """Overrides of :class:`monitor.safety.SafeDistanceParams`, whose defaults match the default
    scenario (every car brakes at up to 8 m/s2, reaction within 1 s >= dt + tau_a); a scenario
    with a disturbed sensor should add its ``eps_v``/``eps_d``."""
    eta: float = 0.0
    """Weight of the robustness in the shaped reward r* = r + eta * rho."""
    rho_clip: float = 100.0
    """The shaping term uses rho clipped to [-rho_clip, rho_clip] (rho itself is reported raw)."""
    history: int = 0
    """States per observation; 0 = the spec's horizon in steps + 1."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    zenoh: Mapping[str, Any] = field(default_factory=dict)
    """Empty: co-simulation and monitor run in this process. Otherwise the fields of
    :class:`agents.remote.RemoteConfig` (run, worker, connect, ...): the steps go over Zenoh to
    ``pomsrl cosim serve`` and ``pomsrl monitor serve`` (docs/protocol.md), with identical results."""


class CarFollowingEnv(gym.Env):
    """Gymnasium environment ``pomsrl/CarFollowing-v0`` (see the module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, config: CarFollowingConfig | Mapping[str, Any] | None = None, **overrides: Any) -> None:
        from monitor import parse
        from monitor.safety import SafeDistanceParams, safe_distance_signals

        self.config = _make_config(config, overrides)
        self.scenario = load_scenario(self.config.scenario)
        needed = [name for name, _ in FEATURES] + [TRUE_SPEED]
        missing = [name for name in needed if name not in self.scenario.signals]
        if missing:
            raise ScenarioError(
                f"scenario {self.config.scenario}: the car-following environment needs the signals "
                f"{', '.join(missing)} in [signals] (it reads {', '.join(needed)})"
            )
        self.formula = parse(self.config.spec)
        self.safe_distance_params = SafeDistanceParams.from_mapping(self.config.safe_distance_params, "safe_distance_params")
        self.derived_signals = safe_distance_signals(self.safe_distance_params, variant=self.config.safe_distance)
        """The monitor's derived signals (d_f_safe, d_b_safe), also used by the safety shield."""
        self.history_length = self.config.history or self.formula.horizon_steps(self.scenario.dt) + 1
        self.backend = self._make_backend(self.derived_signals)
        names = self.backend.signal_names
        self._feature_index = np.array([names.index(name) for name in dict(FEATURES)])
        self._feature_scale = np.array([scale for _, scale in FEATURES])
        self._speed_index = names.index(TRUE_SPEED)
        self._lateral_index = names.index(TRUE_LATERAL)
        self._actions = [self.scenario.actions[name] for name in self.backend.action_names]
        self._history = RollingHistory((len(FEATURES),), self.history_length)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(len(self._actions),), dtype=np.float32)
        self.observation_space = gym.spaces.Box(
            -OBSERVATION_CLIP, OBSERVATION_CLIP, shape=(self.history_length * len(FEATURES),), dtype=np.float32
        )
        self.episode_seed: int | None = None

    # -- Gymnasium API ---------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode; with ``seed`` the whole episode is reproducible.

        Without a seed the episode seed is drawn from the environment's generator, so a
        sequence of episodes is reproducible from the first seed.
        """
        super().reset(seed=seed)
        self.episode_seed = int(self.np_random.integers(0, 2**31 - 1)) if seed is None else int(seed)
        overrides = (options or {}).get("start_values")
        outcome = self.backend.reset(self.episode_seed, overrides)
        rho = outcome.rho
        observation = self._history.reset(self._state(outcome.signals))
        return observation, {"rho": rho, "sat": rho >= 0.0, "episode_seed": self.episode_seed}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != self.action_space.shape or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be {self.action_space.shape[0]} finite numbers in [-1, 1], got {action!r}")
        physical = [a.scale(float(np.clip(x, -1.0, 1.0))) for a, x in zip(self._actions, action)]
        try:
            outcome = self.backend.step(physical)
        except FMUStepError as failure:
            logger.error("episode %s ended by an FMU failure: %s", self.episode_seed, failure)
            observation = self._history.stacked()
            info = {"rho": math.nan, "sat": False, "collision": False, "reward_unshaped": 0.0,
                    "fmu_error": str(failure), "t": failure.time}
            return observation, 0.0, True, False, info
        except MonitorUnavailable as lost:
            if not self.backend.waits_for_monitor:
                raise
            logger.error("episode %s ended: %s", self.episode_seed, lost)
            info = {"rho": math.nan, "sat": False, "collision": False, "reward_unshaped": 0.0,
                    "monitor_error": str(lost), "t": math.nan}
            return self._history.stacked(), 0.0, False, True, info
        signals, rho, ended_by = outcome.signals, outcome.rho, outcome.terminated_by
        collided = ended_by is not None and ended_by.startswith("collision")
        # R_c applies to every crash the scenario terminates on: a collision or leaving the road.
        crashed = ended_by is not None
        reward = car_following_reward(signals[self._speed_index], signals[self._lateral_index], crashed, self.config.reward)
        shaped = reward + self.config.eta * min(max(rho, -self.config.rho_clip), self.config.rho_clip)
        terminated = ended_by is not None
        truncated = not terminated and outcome.step_index >= self.scenario.steps
        info = {"rho": rho, "sat": rho >= 0.0, "collision": collided, "reward_unshaped": reward,
                "terminated_by": ended_by, "t": outcome.time}
        return self._history.push(self._state(signals)), float(shaped), terminated, truncated, info

    def close(self) -> None:
        self.backend.close()
        super().close()

    def _make_backend(self, derived: list) -> SimulationBackend:
        """In-process without a ``zenoh`` table, else over Zenoh to the cosim and monitor processes."""
        if not self.config.zenoh:
            from monitor import OnlineMonitor

            return InProcessBackend(self.scenario, OnlineMonitor(self.formula, self.scenario.dt, derived=derived))
        from agents.remote import RemoteBackend, RemoteConfig
        from monitor.service import describe_monitor

        expected = describe_monitor(self.config.spec, self.config.safe_distance, self.config.safe_distance_params)
        return RemoteBackend(RemoteConfig.from_mapping(self.config.zenoh), self.scenario, expected)

    @property
    def sim(self) -> CoSimulation:
        """The in-process co-simulation (only without a ``zenoh`` table)."""
        return self._in_process().sim

    @property
    def monitor(self) -> OnlineMonitor:
        """The in-process monitor (only without a ``zenoh`` table)."""
        return self._in_process().monitor

    def _in_process(self) -> InProcessBackend:
        if not isinstance(self.backend, InProcessBackend):
            raise AttributeError("this environment steps over Zenoh: the co-simulation and the monitor run in "
                                 "other processes (use env.signals, info['rho'])")
        return self.backend

    # -- helpers ---------------------------------------------------------------------------

    def _state(self, signals: tuple[float, ...]) -> np.ndarray:
        values = np.asarray(signals)[self._feature_index] / self._feature_scale
        return np.clip(values, -OBSERVATION_CLIP, OBSERVATION_CLIP).astype(np.float32)

    @property
    def signals(self) -> dict[str, float]:
        """The current named signals of the co-simulation (for plots and diagnostics)."""
        return self.backend.signal_dict()


def _make_config(config: CarFollowingConfig | Mapping[str, Any] | None, overrides: Mapping[str, Any]) -> CarFollowingConfig:
    """Accept a config object, a plain mapping (from TOML or ``gymnasium.make`` kwargs), or keywords."""
    from dataclasses import fields, replace

    if isinstance(config, CarFollowingConfig):
        base, values = config, dict(overrides)
    else:
        base, values = CarFollowingConfig(), {**(config or {}), **overrides}
    known = {f.name for f in fields(CarFollowingConfig)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ScenarioError(f"unknown car-following option(s) {', '.join(unknown)}; valid: {', '.join(sorted(known))}")
    if isinstance(values.get("reward"), Mapping):
        reward_known = {f.name for f in fields(RewardConfig)}
        bad = sorted(set(values["reward"]) - reward_known)
        if bad:
            raise ScenarioError(f"unknown reward option(s) {', '.join(bad)}; valid: {', '.join(sorted(reward_known))}")
        values["reward"] = RewardConfig(**values["reward"])
    return replace(base, **values)
