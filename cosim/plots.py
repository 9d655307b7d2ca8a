"""The plot every simulated trajectory gets: each named signal over time, one panel each."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

MAX_PANELS = 12
"""Beyond this many signals the plot shows the first ones and says how many it left out."""


def plot_signals(columns: Mapping[str, np.ndarray], names: Sequence[str], path: Path, title: str = "") -> Path:
    """One panel per signal in ``names`` against ``columns["time"]`` (whatever the system: no car axes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = list(names)[:MAX_PANELS]
    figure, axes = plt.subplots(max(1, len(shown)), 1, sharex=True, figsize=(9, 1.6 + 1.4 * len(shown)), squeeze=False)
    for axis, name in zip(axes[:, 0], shown):
        axis.plot(columns["time"], columns[name], linewidth=1.0)
        axis.set_ylabel(name)
        axis.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    left_out = len(names) - len(shown)
    heading = title + (f" ({left_out} more signals in trajectory.csv)" if left_out > 0 else "")
    if heading:
        figure.suptitle(heading)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
