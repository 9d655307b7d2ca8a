"""Figures of the verification report: what the formulas ask for, and where the paper's fail."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pomsrl.carfollowing.safety.params import SafeDistanceParams
from pomsrl.carfollowing.safety.verify import GridOutcome
from pomsrl.monitor.safety.closed_form import closed_form_distance, rss_distance
from pomsrl.monitor.safety.simulate import Manoeuvres, simulate_min_gap


def plot_grids(outcomes: dict[str, GridOutcome], speeds: np.ndarray, out: Path, set_name: str = "default") -> Path:
    """Derived distances, and the paper's minus the simulated requirement, with failures marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [(s, v) for s in ("d_f_safe", "d_b_safe") for v in ("derived", "paper")]
    fig, axes = plt.subplots(2, 2, figsize=(11, 9), constrained_layout=True)
    extent = (speeds[0], speeds[-1], speeds[0], speeds[-1])
    follower = {"d_f_safe": "ego speed v", "d_b_safe": "rear speed v_b"}
    leader = {"d_f_safe": "front speed v_f", "d_b_safe": "ego speed v"}
    for ax, (signal, variant) in zip(axes.ravel(), names):
        outcome = outcomes.get(f"{variant} {signal} [{set_name}]")
        if outcome is None:
            ax.set_axis_off()
            continue
        if variant == "derived":
            image = ax.imshow(outcome.d_safe.T, origin="lower", extent=extent, cmap="viridis")
            ax.set_title(f"{signal} derived [{set_name}] (m)")
        else:
            error = np.maximum(outcome.d_safe, 0) - outcome.required
            limit = float(np.max(np.abs(error))) or 1.0
            image = ax.imshow(error.T, origin="lower", extent=extent, cmap="RdBu", vmin=-limit, vmax=limit)
            unsafe = next(iter(outcome.unsafe.values()))
            ii, jj = np.nonzero(unsafe)
            ax.scatter(speeds[ii], speeds[jj], s=1, c="k", label="collision at d_safe + delta")
            ax.legend(loc="upper left", fontsize=8)
            ax.set_title(f"{signal} paper minus required [{set_name}] (m)")
        ax.set_xlabel(f"{follower[signal]} (m/s)")
        ax.set_ylabel(f"{leader[signal]} (m/s)")
        fig.colorbar(image, ax=ax)
    path = out / f"safe_distances_{set_name}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_closest_approach(out: Path, params: SafeDistanceParams, v_follow: float, v_lead: float) -> Path:
    """A manoeuvre whose closest approach comes before rest: the at-rest (RSS) gap is not enough."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pair = params.pair("d_f_safe")
    limits = (pair.t_react, pair.a_react, pair.b_follow, pair.b_lead)
    arguments = (v_follow, v_lead, *limits, 0.0, 0.0)
    derived = float(closed_form_distance(*arguments))
    at_rest = float(rss_distance(*arguments))
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    for gap, label in (
        (derived, f"start at derived d_safe = {derived:.2f} m"),
        (at_rest, f"start at RSS at-rest value = {at_rest:.2f} m"),
    ):
        _, times, gaps = simulate_min_gap(Manoeuvres(np.array([gap]), v_follow, v_lead, *limits), dt=0.05, record=True)
        ax.plot(times[:, 0], gaps[:, 0], label=label)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("gap (m)")
    ax.set_title(
        f"follower {v_follow:g} m/s brakes {pair.b_follow:g} m/s^2 after {pair.t_react:g} s; "
        f"leader {v_lead:g} m/s brakes {pair.b_lead:g} m/s^2",
        fontsize=9,
    )
    ax.legend()
    path = out / "closest_approach.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
