"""Trajectory plots of evaluation episodes: reward, robustness and actions per step."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_trajectories(trajectories: list[dict[str, np.ndarray]], path: Path, title: str) -> Path:
    """One panel each for reward, rho (if reported) and every action dimension; one line per episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    has_rho = any(np.isfinite(t["rho"]).any() for t in trajectories)
    action_dims = trajectories[0]["action"].shape[1]
    panels = ["reward"] + (["rho"] if has_rho else []) + [f"action[{i}]" for i in range(action_dims)]
    figure, axes = plt.subplots(len(panels), 1, sharex=True, figsize=(8, 2.2 * len(panels)), squeeze=False)
    for episode, trajectory in enumerate(trajectories):
        series = [trajectory["reward"]] + ([trajectory["rho"]] if has_rho else [])
        series += [trajectory["action"][:, i] for i in range(action_dims)]
        for axis, values in zip(axes[:, 0], series):
            axis.plot(values, linewidth=0.8, label=f"episode {episode}")
    for axis, name in zip(axes[:, 0], panels):
        axis.set_ylabel(name)
        axis.grid(alpha=0.3)
    if has_rho:
        axes[1, 0].axhline(0.0, color="black", linewidth=0.8)  # rho >= 0: specification satisfied
    axes[-1, 0].set_xlabel("step")
    axes[0, 0].set_title(title)
    if len(trajectories) <= 10:
        axes[0, 0].legend(fontsize=7, ncol=2)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
