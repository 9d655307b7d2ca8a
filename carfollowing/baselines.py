"""The baseline controllers as policies, so that an agent is scored against them on the same seeds.

``pomsrl evaluate RUN_DIR --baseline idm`` evaluates the IDM controller (and ``stop``, a car
that brakes to a standstill and stands in the lane) exactly as it evaluates the agent: same
environments, seeds, reward and metrics. The controller reads the measured signals, which it
decodes from the newest state of the observation, and its physical action is mapped back into
the normalised action space.
"""

from __future__ import annotations

import numpy as np

from pomsrl.agents.evaluation import Policy
from pomsrl.carfollowing.controllers import BASELINES, make_controller
from pomsrl.carfollowing.env import FEATURES, CarFollowingEnv

__all__ = ["BASELINES", "baseline_policy"]


def baseline_policy(name: str, env: CarFollowingEnv) -> Policy:
    """The controller ``name`` as a policy over (stacked) observations of ``env``."""
    controller = make_controller(name, tuple(env.scenario.signals), env.scenario.actions)
    actions = env.actions
    names, scales = zip(*FEATURES)

    def act(observations: np.ndarray) -> np.ndarray:
        states = np.asarray(observations, dtype=np.float64)[:, -len(FEATURES) :] * np.array(scales)
        rows = []
        for state in states:
            physical = controller.act(dict(zip(names, state.tolist())))
            rows.append([action.normalise(physical.get(action.name, 0.0)) for action in actions])
        return np.array(rows, dtype=np.float32)

    return act
