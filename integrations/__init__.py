"""POM-SRL's pieces for other RL libraries (Stable-Baselines3, CleanRL, RLlib, ...).

:mod:`~pomsrl.integrations.wrappers` holds plain Gymnasium wrappers that bring the method to any
environment and any learner: :class:`~pomsrl.integrations.wrappers.RobustnessMonitor` runs the
online pSTL monitor on the env's signals (observation entries or info values, by name), adds
``info["rho"]`` and shapes the reward (r + eta * rho, the paper's eq. 9);
:class:`~pomsrl.integrations.wrappers.HistoryObservation` gives the learner the h-step history
of observations (the h-MDP). :mod:`~pomsrl.integrations.sb3` (``pip install 'pomsrl[sb3]'``, not
imported here) holds the robustness-prioritised replay as a Stable-Baselines3 replay buffer.
docs/agents.md, "POM-SRL in other libraries", shows the lines a Stable-Baselines3 user writes.
"""

from pomsrl.integrations.wrappers import HistoryObservation, RobustnessMonitor

__all__ = ["HistoryObservation", "RobustnessMonitor"]
