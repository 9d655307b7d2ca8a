"""Plots of a car-following run (the paper's Fig. 6: safe distances and actual gaps)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

PLOT_NAME = "car_following.png"
CAR_FOLLOWING_SIGNALS = frozenset({"d_f", "d_b", "v"})
"""A scenario with these signals gets this plot from ``pomsrl simulate``; others get the generic one."""


def plot_car_following(columns: Mapping[str, np.ndarray], out_dir: Path, title: str = "") -> Path:
    """Gaps (with safe distances where recorded), speeds and acceleration over time.

    Columns that the trajectory lacks are skipped, so the plot works for any scenario that
    defines some of ``d_f``, ``d_b``, ``d_f_true``, ``d_b_true``, ``d_f_safe``, ``d_b_safe``,
    ``v``, ``v_f``, ``v_b``, ``a``, ``acceleration``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    time = columns["time"]
    figure, (gaps, speeds, accel) = plt.subplots(3, 1, sharex=True, figsize=(9, 8))
    styles = {
        "d_f_true": ("front gap d_f", "tab:blue", "-"),
        "d_b_true": ("rear gap d_b", "tab:orange", "-"),
        "d_f": ("measured d_f", "tab:blue", ":"),
        "d_b": ("measured d_b", "tab:orange", ":"),
        "d_f_safe": ("d_f_safe", "tab:blue", "--"),
        "d_b_safe": ("d_b_safe", "tab:orange", "--"),
    }
    for name, (label, color, line) in styles.items():
        if name in columns:
            gaps.plot(time, columns[name], line, color=color, label=label)
    gaps.axhline(0.0, color="black", linewidth=0.8)
    gaps.set_ylabel("distance [m]")
    for name, label in (("v", "ego v"), ("v_f", "front v_f"), ("v_b", "rear v_b")):
        if name in columns:
            speeds.plot(time, columns[name], label=label)
    speeds.set_ylabel("speed [m/s]")
    for name, label in (("acceleration", "commanded"), ("a", "actual")):
        if name in columns:
            accel.plot(time, columns[name], label=label)
    accel.set_ylabel("ego acceleration [m/s²]")
    accel.set_xlabel("time [s]")
    for axes in (gaps, speeds, accel):
        axes.grid(True, alpha=0.3)
        if axes.get_legend_handles_labels()[0]:
            axes.legend(loc="best", fontsize="small")
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    path = out_dir / PLOT_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
