"""The car-following Gymnasium environment: FMU co-simulation + online pSTL monitor.

One ``step(action)``: the normalised action in [-1, 1]^n is scaled onto the scenario's action
ranges, the co-simulation advances one communication step, the monitor turns the new signals
into the robustness rho of the safety spec (``info["rho"]``), and the reward is computed from
the true signals (:mod:`pomsrl.carfollowing.rewards`: by default the following reward, which
ranks safe following above standing still above any crash). Shaping with rho and the h-history
belong to the learner (:mod:`pomsrl.agents`), which owns both settings; the environment states
the horizon of its spec in steps (``spec_horizon_steps``) so the learner can compute h.

Observation: one state, :data:`FEATURES` (gaps, speeds, acceleration, lateral offset, heading)
divided by fixed scales and clipped to [-10, 10].

Episodes terminate on a collision or on leaving the road (the scenario's termination condition
is named in ``info["terminated_by"]``: ``collision_front``, ``collision_rear``, ``off_road``;
both kinds of crash earn the crash penalty R_c), or when an FMU fails (``info["fmu_error"]``),
and are truncated at the scenario's stop time. ``reset(seed=...)`` draws every random start value
(front profile seed, start gaps, sensor noise seed) from that seed alone.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from pomsrl.carfollowing.defaults import DEFAULT_SCENARIO, resolve_spec, scenario_file
from pomsrl.carfollowing.rewards import REWARD_SIGNALS, make_reward
from pomsrl.cosim.errors import ScenarioError
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import load_scenario
from pomsrl.errors import check_known_keys
from pomsrl.fmus import ensure_built
from pomsrl.monitor import OnlineMonitor
from pomsrl.tasks.backends import InProcessBackend, SimulationBackend, StepFailure, step_action

if TYPE_CHECKING:
    from pomsrl.carfollowing.safety import SafeDistanceParams
    from pomsrl.cosim.scenario import Action, Scenario
    from pomsrl.monitor import DerivedSignal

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


OBSERVATION_CLIP = 10.0


@dataclass(frozen=True)
class CarFollowingConfig:
    """Everything that defines the environment; saved with every run."""

    scenario: str = str(DEFAULT_SCENARIO)
    """Scenario TOML (FMUs, wiring, signals): a path or the name of a shipped scenario."""
    spec: str = "default"
    """Safety specification: a pSTL formula, or a named one ("default" with the lane clause, "paper")."""
    safe_distance: str = "derived"
    """``derived`` (CasADi derivation) or ``paper`` (the printed formulas)."""
    safe_distance_params: Mapping[str, float] = field(default_factory=dict)
    """Overrides of :class:`~pomsrl.carfollowing.safety.SafeDistanceParams`; the braking limits and
    disturbance bounds are otherwise read from the scenario (``SCENARIO_LIMITS``)."""
    reward: Mapping[str, Any] = field(default_factory=dict)
    """The reward: ``kind`` ("following", the default, or "paper") and that reward's fields
    (:mod:`pomsrl.carfollowing.rewards`)."""
    zenoh: Mapping[str, Any] = field(default_factory=dict)
    """Empty: co-simulation and monitor run in this process. Otherwise the fields of
    :class:`pomsrl.tasks.remote.RemoteConfig` (run, worker, connect, ...): the steps go over Zenoh to
    ``pomsrl cosim serve`` and ``pomsrl monitor serve`` (docs/protocol.md), with identical results."""

    def limits(self, scenario: Scenario) -> SafeDistanceParams:
        """The limits behind d_f_safe/d_b_safe: the scenario's, with this config's overrides."""
        from pomsrl.carfollowing.safety import SafeDistanceParams

        return SafeDistanceParams.from_scenario(scenario, self.safe_distance_params, "safe_distance_params")

    def derived_signals(self, scenario: Scenario) -> list[DerivedSignal]:
        """The monitor's derived signals d_f_safe and d_b_safe for ``scenario``."""
        from pomsrl.carfollowing.safety import safe_distance_signals

        return safe_distance_signals(self.limits(scenario), variant=self.safe_distance)

    def monitor_description(self, scenario: Scenario) -> dict[str, object]:
        """What a monitor process must report (its info) to compute what this config says."""
        from pomsrl.monitor.service import describe_monitor

        return describe_monitor(resolve_spec(self.spec).text, self.derived_signals(scenario))

    def monitor_arguments(self) -> list[str]:
        """``pomsrl monitor serve`` options for a monitor that computes what this config says."""
        arguments = [
            "monitor",
            "serve",
            "--spec",
            resolve_spec(self.spec).text,
            "--scenario",
            str(self.scenario),
            "--safe-distances",
            self.safe_distance,
        ]
        for name, value in sorted(self.safe_distance_params.items()):
            arguments += ["--param", f"{name}={float(value)!r}"]
        return arguments


class CarFollowingEnv(gym.Env):
    """Gymnasium environment ``pomsrl/CarFollowing-v0`` (see the module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, config: CarFollowingConfig | Mapping[str, Any] | None = None, **overrides: Any) -> None:
        from pomsrl.monitor import parse

        self.config = _make_config(config, overrides)
        self.scenario = load_scenario(scenario_file(self.config.scenario))
        ensure_built(instance.fmu for instance in self.scenario.instances.values())
        needed = list(dict.fromkeys([name for name, _ in FEATURES] + list(REWARD_SIGNALS)))
        missing = [name for name in needed if name not in self.scenario.signals]
        if missing:
            raise ScenarioError(
                f"scenario {self.config.scenario}: the car-following environment needs the signals "
                f"{', '.join(missing)} in [signals] (it reads {', '.join(needed)})"
            )
        self.formula = parse(resolve_spec(self.config.spec).text)
        self.reward = make_reward(self.config.reward, self.scenario.steps)
        self.safe_distance_params = self.config.limits(self.scenario)
        self.derived_signals = self.config.derived_signals(self.scenario)
        """The monitor's derived signals (d_f_safe, d_b_safe), also used by the safety shield."""
        self.spec_horizon_steps = self.formula.horizon_steps(self.scenario.dt)
        """The spec's horizon in steps: a learner's h-history holds this many past states + 1."""
        self.backend = self._make_backend(self.derived_signals)
        names = self.backend.signal_names
        self._feature_index = np.array([names.index(name) for name in dict(FEATURES)])
        self._feature_scale = np.array([scale for _, scale in FEATURES])
        self._reward_index = [names.index(name) for name in REWARD_SIGNALS]
        self._actions = [self.scenario.actions[name] for name in self.backend.action_names]
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(len(self._actions),), dtype=np.float32)
        self.observation_space = gym.spaces.Box(
            -OBSERVATION_CLIP, OBSERVATION_CLIP, shape=(len(FEATURES),), dtype=np.float32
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
        self._observation = self._state(outcome.signals)
        return self._observation, {"rho": rho, "sat": rho >= 0.0, "episode_seed": self.episode_seed}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        outcome = step_action(self.backend, self._actions, action, self.episode_seed)
        if isinstance(outcome, StepFailure):
            return self._observation, 0.0, outcome.terminated, outcome.truncated, outcome.info
        signals, rho, ended_by = outcome.signals, outcome.rho, outcome.terminated_by
        # R_c applies to every crash the scenario terminates on: a collision or leaving the road.
        crashed = ended_by is not None
        v, gap, lateral = (signals[i] for i in self._reward_index)
        reward = self.reward(v, gap, lateral, crashed)
        terminated = ended_by is not None
        truncated = not terminated and outcome.step_index >= self.scenario.steps
        info = {
            "rho": rho,
            "sat": rho >= 0.0,
            "reward": reward,
            "terminated_by": ended_by,
            "t": outcome.time,
        }
        self._observation = self._state(signals)
        return self._observation, float(reward), terminated, truncated, info

    def close(self) -> None:
        self.backend.close()
        super().close()

    def _make_backend(self, derived: list) -> SimulationBackend:
        """In-process without a ``zenoh`` table, else over Zenoh to the cosim and monitor processes."""
        if not self.config.zenoh:
            from pomsrl.monitor import OnlineMonitor

            return InProcessBackend(self.scenario, OnlineMonitor(self.formula, self.scenario.dt, derived=derived))
        from pomsrl.monitor.service import describe_monitor
        from pomsrl.tasks.remote import RemoteBackend, RemoteConfig

        expected = describe_monitor(resolve_spec(self.config.spec).text, derived)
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
            raise AttributeError(
                "this environment steps over Zenoh: the co-simulation and the monitor run in "
                "other processes (use env.signals, info['rho'])"
            )
        return self.backend

    # -- helpers ---------------------------------------------------------------------------

    def _state(self, signals: tuple[float, ...]) -> np.ndarray:
        values = np.asarray(signals)[self._feature_index] / self._feature_scale
        return np.clip(values, -OBSERVATION_CLIP, OBSERVATION_CLIP).astype(np.float32)

    @property
    def signals(self) -> dict[str, float]:
        """The current named signals of the co-simulation (for plots and diagnostics)."""
        return self.backend.signal_dict()

    @property
    def actions(self) -> list[Action]:
        """The scenario's actions in the order of the action vector: names, units and the map of
        the normalised value onto the physical one, for baselines and for plots in units."""
        return list(self._actions)


def _make_config(
    config: CarFollowingConfig | Mapping[str, Any] | None, overrides: Mapping[str, Any]
) -> CarFollowingConfig:
    """Accept a config object, a plain mapping (from TOML or ``gymnasium.make`` kwargs), or keywords."""
    from dataclasses import fields, replace

    if isinstance(config, CarFollowingConfig):
        base, values = config, dict(overrides)
    else:
        base, values = CarFollowingConfig(), {**(config or {}), **overrides}
    known = sorted(f.name for f in fields(CarFollowingConfig))
    check_known_keys(values, known, "", ScenarioError, what="car-following option")
    return replace(base, **values)
