"""Plot offline robustness like the paper's Fig. 7: Boolean satisfaction above, robustness below."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pomsrl.monitor.errors import MonitorError


def plot_robustness(times: np.ndarray, robustness: np.ndarray, title: str, path: Path) -> Path:
    """Write a two-panel PNG (satisfied = robustness >= 0, and robustness) to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    check_plot_path(path)
    figure, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(8, 4.5), gridspec_kw={"height_ratios": [1, 2]})
    top.step(times, (robustness >= 0).astype(int), where="post", color="tab:green")
    top.set_yticks([0, 1], ["violated", "satisfied"])
    top.set_ylim(-0.2, 1.2)
    finite = np.where(np.isfinite(robustness), robustness, np.nan)
    bottom.plot(times, finite, color="tab:blue", label="robustness")
    bottom.axhline(0.0, color="black", linewidth=0.8)
    bottom.fill_between(times, finite, 0, where=finite < 0, color="tab:red", alpha=0.3, label="violation")
    bottom.set_xlabel("time [s]")
    bottom.set_ylabel("robustness")
    bottom.legend(loc="best")
    top.set_title(title if len(title) < 90 else title[:87] + "...", fontsize=9)
    figure.tight_layout()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(path, dpi=120)
    except OSError as error:  # a full disk: savefig's error names no file
        raise OSError(error.errno, error.strerror, str(path)) from error
    finally:
        plt.close(figure)
    return path


def check_plot_path(path: Path) -> None:
    """Refuse, before any work, a plot file whose suffix matplotlib cannot write (``x.xyz``)."""
    from matplotlib.backend_bases import FigureCanvasBase

    formats = FigureCanvasBase.get_supported_filetypes()
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in formats:
        raise MonitorError(
            f"cannot plot to {path}: {'no suffix' if not suffix else f'.{suffix} is not an image format'}; "
            f"use one of {', '.join('.' + name for name in sorted(formats))} (e.g. {path.with_suffix('.png').name})"
        )
