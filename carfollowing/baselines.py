"""The baseline controllers as policies, so that an agent is scored against them on the same seeds.

``pomsrl evaluate RUN_DIR --baseline idm`` evaluates the IDM controller (and ``stop``, a car
that brakes to a standstill and stands in the lane) exactly as it evaluates the agent: same
environments, seeds, reward and metrics. The controller reads the measured signals, which it
decodes from the newest state of the observation, and its physical action is mapped back into
the normalised action space.

Two reference controllers keep per-environment state and are therefore
:class:`~pomsrl.agents.evaluation.EpisodePolicy` objects: ``mpc`` (receding horizon on the
measured signals, :mod:`pomsrl.carfollowing.mpc`) and ``oracle`` (the same optimiser on the true
state with perfect preview, :mod:`pomsrl.carfollowing.oracle`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from pomsrl.agents.evaluation import EpisodePolicy, Policy, evaluate_policy, summarise
from pomsrl.carfollowing.controllers import BASELINES, make_controller
from pomsrl.carfollowing.env import FEATURES, CarFollowingEnv

if TYPE_CHECKING:
    import gymnasium as gym

    from pomsrl.carfollowing.mpc import SolveStats

__all__ = ["BASELINES", "baseline_policy", "score_baseline"]


def _decode(observations: np.ndarray) -> list[dict[str, float]]:
    """The measured signals of the newest state of each (stacked) observation."""
    names, scales = zip(*FEATURES)
    states = np.asarray(observations, dtype=np.float64)[:, -len(FEATURES) :] * np.array(scales)
    return [dict(zip(names, state.tolist())) for state in states]


def _normalised(env: CarFollowingEnv, physical: Mapping[str, float]) -> list[float]:
    return [action.normalise(physical.get(action.name, 0.0)) for action in env.actions]


def baseline_policy(name: str, env: CarFollowingEnv) -> Policy | EpisodePolicy:
    """The controller ``name`` as a policy over (stacked) observations of ``env``."""
    if name == "mpc":
        return ReferencePolicy(lambda unwrapped: _MeasuredMPC(unwrapped))
    if name == "oracle":
        return ReferencePolicy(_oracle)
    controller = make_controller(name, tuple(env.scenario.signals), env.scenario.actions)

    def act(observations: np.ndarray) -> np.ndarray:
        rows = [_normalised(env, controller.act(signals)) for signals in _decode(observations)]
        return np.array(rows, dtype=np.float32)

    return act


def score_baseline(
    name: str, envs: Sequence[gym.Env], episodes: int | Sequence[int], **evaluation: Any
) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """The baseline ``name`` on evaluation episodes of ``envs``: its rows and its summary, the
    summary with the policy's own figures (an optimiser's solve times). ``evaluation``: the other
    keywords of :func:`~pomsrl.agents.evaluation.evaluate_policy` (eval_seed, rho_key, ...)."""
    policy = baseline_policy(name, cast(CarFollowingEnv, envs[0].unwrapped))
    rows = evaluate_policy(envs, policy, history=1, episodes=episodes, **evaluation)
    diagnostics = policy.diagnostics() if isinstance(policy, EpisodePolicy) else {}
    return rows, {**summarise(rows), **diagnostics}


class _MeasuredMPC:
    """The MPC of one environment, fed the measured signals decoded from the observation."""

    def __init__(self, env: CarFollowingEnv) -> None:
        from pomsrl.carfollowing.mpc import make_mpc

        self.controller = make_mpc(env)
        self.stats: SolveStats = self.controller.problem.stats

    def start(self) -> None:
        self.controller.reset()

    def act(self, signals: Mapping[str, float]) -> dict[str, float]:
        return self.controller.act(signals)


def _oracle(env: CarFollowingEnv) -> Any:
    from pomsrl.carfollowing.oracle import Oracle

    oracle = Oracle(env)

    class _Adapter:
        stats = oracle.stats

        def start(self) -> None:
            oracle.start()

        def act(self, signals: Mapping[str, float]) -> dict[str, float]:
            return oracle.act()

    return _Adapter()


class ReferencePolicy(EpisodePolicy):
    """One controller per environment, made on first use by ``make`` from the unwrapped environment."""

    def __init__(self, make: Callable[[CarFollowingEnv], Any]) -> None:
        self._make = make
        self._controllers: dict[int, Any] = {}
        self._envs: dict[int, CarFollowingEnv] = {}

    def start(self, index: int, env: gym.Env) -> None:
        unwrapped = env.unwrapped
        if not isinstance(unwrapped, CarFollowingEnv):
            raise TypeError(f"the reference controllers drive the car-following env, not {type(unwrapped).__name__}")
        if self._envs.get(index) is not unwrapped:
            self._envs[index], self._controllers[index] = unwrapped, self._make(unwrapped)
        self._controllers[index].start()

    def act(self, observations: np.ndarray, indices: np.ndarray) -> np.ndarray:
        rows = []
        for signals, index in zip(_decode(observations), indices.tolist()):
            rows.append(_normalised(self._envs[index], self._controllers[index].act(signals)))
        return np.array(rows, dtype=np.float32)

    def diagnostics(self) -> dict[str, float]:
        from pomsrl.carfollowing.mpc import SolveStats

        merged = SolveStats()
        for controller in self._controllers.values():
            merged.merge(controller.stats)
        return merged.summary() if merged.times else {}
