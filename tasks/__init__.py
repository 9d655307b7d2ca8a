"""Safe-RL tasks from a file: any scenario and any pSTL spec as one Gymnasium environment.

Below the case studies and above the engines: a task file (:mod:`~pomsrl.tasks.task`, docs/tasks.md)
names a scenario, what the learner observes, the reward, termination and the spec; the
environment ``pomsrl/Task-v0`` (:mod:`~pomsrl.tasks.env`) runs it, with the co-simulation and the
monitor wired by :mod:`~pomsrl.tasks.backends`. Importing the package registers the environment
with Gymnasium (a training config names it ``pomsrl.tasks:pomsrl/Task-v0``); the shipped task is
``cartpole``, gymnasium's CartPole-v1 on pomsrl's CartPole FMU.
"""

import gymnasium

from pomsrl.tasks.task import TASK_ENV_ID, Task, TaskError, load_task, shipped_tasks

if TASK_ENV_ID not in gymnasium.registry:
    gymnasium.register(TASK_ENV_ID, entry_point="pomsrl.tasks.env:TaskEnv")

__all__ = ["TASK_ENV_ID", "Task", "TaskError", "load_task", "shipped_tasks"]
