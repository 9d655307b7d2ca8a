"""The car-following Gymnasium environment and the DDPG family of agents.

Importing this package registers ``pomsrl/CarFollowing-v0`` with Gymnasium; the
environment module itself (FMUs, monitor) loads only when an environment is made.
"""

import gymnasium

ENV_ID = "pomsrl/CarFollowing-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point="agents.car_following_env:CarFollowingEnv")
