"""The paper's case study: an ego car between a front and a rear car, as a Gymnasium task.

Everything about cars lives here, on top of the generic engines: the scenario and training
configs it ships (:mod:`~pomsrl.carfollowing.defaults`), the safety spec, the safe distances and
their limits read from the scenario (:mod:`~pomsrl.carfollowing.safety`), the environment
``pomsrl/CarFollowing-v0`` (:mod:`~pomsrl.carfollowing.env`), its reward, the safety shield and
the IDM baseline controller. Importing the package registers the environment with Gymnasium
and the shield with the learners; the heavy modules load only when an environment is made.
"""

import gymnasium

from pomsrl.agents.shield import register_shield
from pomsrl.carfollowing.defaults import DEFAULT_SCENARIO, DEFAULT_SPEC

ENV_ID = "pomsrl/CarFollowing-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point="pomsrl.carfollowing.env:CarFollowingEnv")


def _car_following_shield(env):  # noqa: ANN001, ANN202 - imported lazily: the shield loads the env module
    from pomsrl.carfollowing.shield import CarFollowingShield

    return CarFollowingShield.from_env(env)


register_shield("car-following", _car_following_shield)

__all__ = ["DEFAULT_SCENARIO", "DEFAULT_SPEC", "ENV_ID"]
