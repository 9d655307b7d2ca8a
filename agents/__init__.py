"""The car-following Gymnasium environment and the DDPG family of agents."""
