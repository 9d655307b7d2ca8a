"""The DDPG family of learners for any Gymnasium environment with a Box action space.

Learners, replay buffers (uniform, PER, the paper's robustness-ranked RPER), exploration
noise, the h-history, training with checkpoints and resume, and evaluation. Nothing here
knows about cars or FMUs: robustness arrives as ``info["rho"]`` from whatever monitored
environment is trained on (the case study's is :mod:`pomsrl.carfollowing`).
"""
