"""Trajectory plots of evaluation episodes: reward, robustness and actions per step, for the
policy and the baselines it was scored against, on the same axes."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

Trajectories = list[dict[str, np.ndarray]]
"""Per-step ``reward``, ``rho`` and ``action`` of each episode (:func:`~pomsrl.agents.evaluation.evaluate_policy`)."""


@dataclass(frozen=True)
class ActionAxis:
    """How one action dimension is drawn: a label with its unit and the map from the policy's
    normalised value in [-1, 1] onto what the environment applies, which is what a reader knows
    (``acceleration [m/s2]``, not ``action[0]``)."""

    label: str
    to_env: Callable[[float], float]


def trajectory_figure(
    series: Mapping[str, Trajectories], title: str, actions: Sequence[ActionAxis] | None = None
) -> Figure:
    """One panel each for reward, rho (if reported) and every action dimension; one colour per
    series (the policy, each baseline), one line per episode, a legend entry per series.

    ``actions`` defaults to the normalised values, labelled ``action[i] (normalised)``.
    """
    from matplotlib.figure import Figure  # no pyplot: nothing to close, no backend to choose

    episodes = [trajectory for trajectories in series.values() for trajectory in trajectories]
    has_rho = any(np.isfinite(t["rho"]).any() for t in episodes)
    if actions is None:
        actions = [ActionAxis(f"action[{i}] (normalised)", float) for i in range(episodes[0]["action"].shape[1])]
    panels = ["reward"] + (["rho"] if has_rho else []) + [action.label for action in actions]
    figure = Figure(figsize=(8, 2.2 * len(panels)))
    axes = figure.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    for colour, (name, trajectories) in enumerate(series.items()):
        for episode, trajectory in enumerate(trajectories):
            values = [trajectory["reward"]] + ([trajectory["rho"]] if has_rho else [])
            for i, action in enumerate(actions):
                values.append(np.array([action.to_env(float(x)) for x in trajectory["action"][:, i]]))
            for axis, line in zip(axes, values):
                axis.plot(line, linewidth=0.8, color=f"C{colour}", label=name if episode == 0 else None)
    for axis, name in zip(axes, panels):
        axis.set_ylabel(name)
        axis.grid(alpha=0.3)
    if has_rho:
        axes[1].axhline(0.0, color="black", linewidth=0.8)  # rho >= 0: specification satisfied
    axes[-1].set_xlabel("step")
    axes[0].set_title(title)
    axes[0].legend(fontsize=7)
    figure.tight_layout()
    return figure


def plot_trajectories(
    series: Mapping[str, Trajectories], path: Path, title: str, actions: Sequence[ActionAxis] | None = None
) -> Path:
    """Write :func:`trajectory_figure` to ``path``."""
    trajectory_figure(series, title, actions).savefig(path, dpi=110)
    return path
