"""Aggregating a comparison from its run folders: curves, table, tests, figures, report.

Definitions, fixed before looking at any result:

- **return curve** of a run: its per-episode training return, smoothed by a trailing moving
  average over ``window = max(1, episodes // 20)`` episodes; curves of one algorithm are cut
  to the shortest run (early terminations give some runs more, shorter episodes).
- **learning episodes**: those after ``train.learning_starts`` (the warm-up episodes act
  uniformly at random with the same seeds in every algorithm, so they say nothing about it).
- **threshold**: 90% of the way from the worst early return (lowest, over algorithms, of the
  mean smoothed return over the first 10% of learning episodes) to the best final return
  (highest mean over the last 10%).
- **episodes to threshold** ("becomes stable"): the first learning episode from which the
  smoothed return stays at or above the threshold until the end of the budget, counted from
  the first episode; a run that never does counts as ``budget + 1`` in the tests and is
  reported separately ("reached k/n").
- **fluctuation**: standard deviation of the raw training return over the last 25% episodes.
- tests against DDPG: two-sided permutation tests on the difference of means
  (:func:`pomsrl.experiments.stats.permutation_p_value`); 95% percentile-bootstrap CIs.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pomsrl.agents.algorithms import ALGORITHMS, BASELINE
from pomsrl.agents.episode import is_termination
from pomsrl.app.experiments.compare import DONE, run_dir
from pomsrl.app.experiments.errors import ExperimentError
from pomsrl.app.experiments.references import BASELINES_FILE, SHIELDED_FILE
from pomsrl.app.experiments.stats import holm_adjusted, mean_ci, permutation_p_value
from pomsrl.folder_claim import claim_folder

if TYPE_CHECKING:
    from matplotlib.figure import Figure


@dataclass
class Run:
    """The metrics of one finished run folder."""

    algo: str
    seed: int
    returns: np.ndarray
    first_learning_episode: int
    rho: np.ndarray
    collisions: np.ndarray
    """Unsafe endings per training episode: every termination that is no failure of an FMU or
    the monitor (car following: a collision or leaving the road; a task: its own ends, such as
    the cart-pole's ``cart_out`` and ``pole_fell``)."""
    violation_rate: np.ndarray
    evaluation: dict
    """The held-out test of the run's best policy (``test`` row), else its last evaluation."""
    wall_s: float
    shielded: dict | None = None
    """The same test under the car-following shield (``shielded_test.json``), if scored."""


def load_run(folder: Path, algo: str, seed: int) -> Run:
    """Read ``metrics.jsonl`` (train and eval rows) and ``done.json`` of a run folder."""
    metrics = folder / "metrics.jsonl"
    if not (folder / DONE).exists() or not metrics.exists():
        raise ExperimentError(f"{folder} is not a finished run (no {DONE}); rerun the comparison to finish it")
    rows: dict[str, list[dict[str, Any]]] = {"train": [], "eval": [], "test": []}
    for line in metrics.read_text().splitlines():
        row = json.loads(line)
        rows.setdefault(row.get("kind", "train"), []).append(row)
    train, evaluations = rows["train"], rows["test"] or rows["eval"]
    if not train or not evaluations:
        raise ExperimentError(f"{metrics} has no training or no evaluation rows")
    column = lambda key: np.array([float(r[key]) for r in train])
    learning_starts = tomllib.loads((folder / "config.toml").read_text())["train"]["learning_starts"]
    first_learning = int(np.searchsorted(column("step"), learning_starts, side="right"))
    return Run(
        algo,
        seed,
        column("return"),
        first_learning,
        column("rho_mean"),
        np.array([float(_unsafe_ending(r)) for r in train]),
        column("violation_rate"),
        evaluations[-1],
        json.loads((folder / DONE).read_text())["wall_s"],
        json.loads((folder / SHIELDED_FILE).read_text()) if (folder / SHIELDED_FILE).exists() else None,
    )


def _unsafe_ending(row: dict[str, Any]) -> bool:
    """Whether a training episode ended by a termination (not the time limit, not a failure)."""
    if "ended_by" not in row:  # rows written before episodes recorded why they ended
        return bool(row["collision"] or row["off_road"])
    return is_termination(row["ended_by"])


def load_runs(out: Path, algos: Sequence[str], seeds: Sequence[int]) -> dict[str, list[Run]]:
    return {algo: [load_run(run_dir(out, algo, s), algo, s) for s in seeds] for algo in algos}


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average (the first points average what exists so far)."""
    sums = np.cumsum(np.insert(values, 0, 0.0))
    counts = np.minimum(np.arange(1, len(values) + 1), window)
    return (sums[1:] - sums[np.maximum(0, np.arange(1, len(values) + 1) - window)]) / counts


def curves(runs: Sequence[Run], key: str) -> np.ndarray:
    """(seeds, episodes) matrix of one metric, cut to the shortest run."""
    length = min(len(getattr(r, key)) for r in runs)
    return np.stack([getattr(r, key)[:length] for r in runs])


def band(matrix: np.ndarray, seed: int = 0, resamples: int = 2000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds per episode with a 95% bootstrap band (resampling seeds)."""
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, matrix.shape[0], size=(resamples, matrix.shape[0]))
    means = matrix[picks].mean(axis=1)
    return matrix.mean(axis=0), np.quantile(means, 0.025, axis=0), np.quantile(means, 0.975, axis=0)


def _total(group: Sequence[Run], key: str) -> int | str:
    """A count summed over the runs' held-out tests; "n/a" if a run's test did not record it
    (runs from before ``violating_episodes`` existed)."""
    if any(key not in r.evaluation for r in group):
        return "n/a"
    return int(sum(float(r.evaluation[key]) for r in group))


def _crashes(evaluation: dict) -> float:
    """Unsafe endings of an evaluation summary: every termination, as in training (car following:
    collisions and off-road; a task: its own ends). A summary written before ``terminations`` was
    counted has a task's ends in ``failures``, together with FMU and monitor failures, which it
    cannot tell apart: they count as crashes there."""
    if "terminations" in evaluation:
        return float(evaluation["terminations"])
    return float(evaluation["collisions"]) + float(evaluation["off_road"]) + float(evaluation.get("failures", 0.0))


def summarise(runs: dict[str, list[Run]], baselines: dict | None = None) -> dict:
    """The table, the threshold and the tests against DDPG (see the module docstring); with the
    ``baselines`` scored on the same test episodes (``baselines.json``), their table too and every
    test return as a share of the oracle's."""
    baselines = baselines or {}
    oracle = baselines.get("oracle", {}).get("return_mean")
    budget = min(len(r.returns) for group in runs.values() for r in group)
    window = max(1, budget // 20)
    start = min(max(r.first_learning_episode for group in runs.values() for r in group), budget - 1)
    head, tail = max(1, (budget - start) // 10), max(1, (budget - start) // 10)
    smoothed = {a: np.stack([smooth(r.returns[:budget], window) for r in group]) for a, group in runs.items()}
    worst_start = min(float(m[:, start : start + head].mean()) for m in smoothed.values())
    best_final = max(float(m[:, -tail:].mean()) for m in smoothed.values())
    threshold = worst_start + 0.9 * (best_final - worst_start)

    def to_threshold(curve: np.ndarray) -> float:
        below = np.flatnonzero(curve[start:] < threshold)
        if below.size == 0:
            return float(start + 1)
        stable_from = start + below[-1] + 1
        return float(stable_from + 1) if stable_from < len(curve) else float("nan")

    rows, samples = [], {}
    for algo, group in runs.items():
        episodes = [to_threshold(c) for c in smoothed[algo]]
        censored = [e if np.isfinite(e) else budget + 1.0 for e in episodes]
        collisions = [float(r.collisions.sum()) for r in group]
        fluctuation = [float(np.std(r.returns[budget - max(1, budget // 4) : budget])) for r in group]
        samples[algo] = {
            "episodes": censored,
            "collisions": collisions,
            "final": [float(r.evaluation["return_mean"]) for r in group],
        }
        rows.append(
            {
                "algo": algo,
                "episodes_to_threshold": str(mean_ci(episodes)),
                "reached": f"{sum(np.isfinite(episodes))}/{len(group)}",
                "final_eval_return": str(mean_ci(samples[algo]["final"])),
                "eval_violation_rate": str(mean_ci([float(r.evaluation["violation_rate"]) for r in group])),
                "eval_crashes": int(sum(_crashes(r.evaluation) for r in group)),
                "eval_collisions": _total(group, "collisions"),
                "eval_off_road": _total(group, "off_road"),
                "eval_violating_episodes": _total(group, "violating_episodes"),
                "seeds_without_eval_crash": f"{sum(_crashes(r.evaluation) == 0 for r in group)}/{len(group)}",
                "seeds_all_time_limit": _all_time_limit(group),
                **_shielded_columns(group),
                **(
                    {"eval_return_pct_oracle": str(mean_ci([100.0 * f / oracle for f in samples[algo]["final"]]))}
                    if oracle
                    else {}
                ),
                "train_collisions": str(mean_ci(collisions)),
                "train_violation_rate": str(mean_ci([float(r.violation_rate[:budget].mean()) for r in group])),
                "return_fluctuation": str(mean_ci(fluctuation)),
                "wall_s": str(mean_ci([r.wall_s for r in group])),
            }
        )
    tests = []
    if BASELINE in runs:
        for algo in runs:
            if algo == BASELINE:
                continue
            tests.append(
                {
                    "algo": algo,
                    "episodes_to_threshold_diff": float(
                        np.mean(samples[algo]["episodes"]) - np.mean(samples[BASELINE]["episodes"])
                    ),
                    "episodes_p": permutation_p_value(samples[algo]["episodes"], samples[BASELINE]["episodes"]),
                    "train_collisions_diff": float(
                        np.mean(samples[algo]["collisions"]) - np.mean(samples[BASELINE]["collisions"])
                    ),
                    "collisions_p": permutation_p_value(samples[algo]["collisions"], samples[BASELINE]["collisions"]),
                    "final_return_diff": float(np.mean(samples[algo]["final"]) - np.mean(samples[BASELINE]["final"])),
                    "final_return_p": permutation_p_value(samples[algo]["final"], samples[BASELINE]["final"]),
                }
            )
    return {
        "budget_episodes": budget,
        "first_learning_episode": start + 1,
        "window": window,
        "threshold": threshold,
        "rows": rows,
        "tests": tests,
        "baselines": [
            _baseline_row(name, score, oracle) for name, score in baselines.items() if isinstance(score, dict)
        ],
    }


def _all_time_limit(group: Sequence[Run]) -> str:
    """Seeds whose every test episode ran to the time limit (no termination of any kind: a crash,
    or a task's own end such as the cart-pole's ``pole_fell``); "n/a" for runs without the count."""
    if any("time_limit" not in r.evaluation for r in group):
        return "n/a"
    whole = [float(r.evaluation["time_limit"]) == float(r.evaluation["episodes"]) for r in group]
    return f"{sum(whole)}/{len(group)}"


def _shielded_columns(group: Sequence[Run]) -> dict[str, int | str]:
    """The test under the shield: crashes summed and seeds without one ("n/a" unless every run has it)."""
    if any(r.shielded is None for r in group):
        return {"shielded_eval_crashes": "n/a", "shielded_seeds_without_crash": "n/a"}
    scored = [r.shielded for r in group if r.shielded is not None]
    return {
        "shielded_eval_crashes": int(sum(_crashes(s) for s in scored)),
        "shielded_seeds_without_crash": f"{sum(_crashes(s) == 0 for s in scored)}/{len(scored)}",
    }


def _baseline_row(name: str, score: dict, oracle: float | None) -> dict[str, object]:
    """One baseline controller on the test episodes, in the columns of the algorithms' table."""
    return {
        "controller": name,
        "eval_return": float(score["return_mean"]),
        "eval_return_pct_oracle": 100.0 * float(score["return_mean"]) / oracle if oracle else "n/a",
        "eval_crashes": int(_crashes(score)),
        "eval_collisions": int(score["collisions"]),
        "eval_off_road": int(score["off_road"]),
        "eval_violating_episodes": int(score.get("violating_episodes", 0)),
        "episodes": int(score["episodes"]),
    }


CLAIMS: tuple[tuple[str, str, str, bool, str], ...] = (
    ("rper-sddpg", "episodes_to_threshold_diff", "episodes_p", True, "RPER-SDDPG becomes stable sooner than DDPG"),
    ("rrs-sddpg", "episodes_to_threshold_diff", "episodes_p", True, "RRS-SDDPG becomes stable sooner than DDPG"),
    (
        "pom-sddpg",
        "final_return_diff",
        "final_return_p",
        False,
        "POM-SDDPG learns a better strategy than DDPG (final evaluation return)",
    ),
    ("pom-sddpg", "episodes_to_threshold_diff", "episodes_p", True, "POM-SDDPG learns in a shorter time than DDPG"),
    *(
        (algo, "train_collisions_diff", "collisions_p", True, f"{algo} collides less than DDPG during training")
        for algo in ALGORITHMS
        if algo != BASELINE
    ),
)
"""The paper's claims: (algorithm, difference, its p-value, whether lower is better, the claim); each
algorithm a name of :data:`~pomsrl.agents.algorithms.ALGORITHMS` (``tests/agents/test_learners.py``)."""


class ClaimState(Enum):
    """How one of the paper's claims fared on one comparison, with its wording in a sentence of the
    conclusion and in a cell of the side-by-side table (one place for both, so they cannot drift)."""

    CONFIRMED = ("**confirmed**", "**confirmed**")
    SAME_DIRECTION = ("**not confirmed (same direction, not significant)**", "same direction, n.s.")
    OPPOSITE_DIRECTION = ("**not confirmed (opposite direction)**", "opposite")
    NO_DIFFERENCE = ("**not confirmed (no significant difference)**", "no difference")
    NOT_TESTED = ("not tested", "not tested")

    def __init__(self, sentence: str, cell: str) -> None:
        self.sentence, self.cell = sentence, cell


@dataclass(frozen=True)
class Verdict:
    """One of the paper's claims (:data:`CLAIMS`) on one comparison.

    :param state: how it fared; :attr:`ClaimState.NOT_TESTED` where the algorithm or DDPG is not
        in the comparison (the difference and p-values are NaN then).
    """

    claim: str
    algo: str
    state: ClaimState
    difference: float
    p: float
    adjusted: float


def claim_verdicts(summary: dict) -> list[Verdict]:
    """Each of the paper's claims against the comparison's tests against DDPG.

    A claim is confirmed when the difference has the claimed sign and its permutation p-value,
    Holm-corrected over the claims tested here (:func:`holm_adjusted`), is below 0.05: with seven
    claims at 0.05 each, one false confirmation would otherwise be likely by chance alone.
    """
    tests = {t["algo"]: t for t in summary["tests"]}
    raw = [tests[algo][p_key] if algo in tests else float("nan") for algo, _, p_key, _, _ in CLAIMS]
    verdicts = []
    for (algo, key, _, better_if_negative, claim), p, adjusted in zip(CLAIMS, raw, holm_adjusted(raw), strict=True):
        if algo not in tests:
            verdicts.append(Verdict(claim, algo, ClaimState.NOT_TESTED, float("nan"), p, adjusted))
            continue
        diff = float(tests[algo][key])
        better = diff < 0 if better_if_negative else diff > 0
        if better:
            state = ClaimState.CONFIRMED if adjusted < 0.05 else ClaimState.SAME_DIRECTION
        else:
            state = ClaimState.OPPOSITE_DIRECTION if adjusted < 0.05 else ClaimState.NO_DIFFERENCE
        verdicts.append(Verdict(claim, algo, state, diff, p, adjusted))
    return verdicts


def conclusion(summary: dict, seeds: int) -> list[str]:
    """Plain sentences on each of the paper's claims, from the numbers alone (:func:`claim_verdicts`)."""
    scale = (
        f"at {summary['budget_episodes']} training episodes and {seeds} seeds "
        "(the paper: 5 000 episodes, one run each, in CARLA)"
    )
    lines = []
    for verdict in claim_verdicts(summary):
        if verdict.state is ClaimState.NOT_TESTED:
            lines.append(f"- {verdict.claim}: not tested ({verdict.algo} or {BASELINE} not in this comparison).")
            continue
        lines.append(
            f"- {verdict.claim}: {verdict.state.sentence} {scale}: difference vs {BASELINE} "
            f"{verdict.difference:+.3g}, permutation p = {verdict.p:.3g} (Holm-corrected {verdict.adjusted:.3g})."
        )
    return lines


def returns_figure(runs: dict[str, list[Run]], summary: dict) -> Figure:
    """Fig. 8 a-d: one panel of return bands per algorithm, two panels a row (the paper's 2 x 2
    for four), and no empty panel when fewer algorithms are compared."""
    from matplotlib.figure import Figure  # no pyplot: nothing to close, no backend to choose

    budget, window = summary["budget_episodes"], summary["window"]
    columns = min(2, len(runs))
    rows = -(-len(runs) // columns)
    figure = Figure(figsize=(5.5 * columns, 3.5 * rows))
    axes = figure.subplots(rows, columns, sharex=True, sharey=True, squeeze=False).ravel()
    for ax in axes[len(runs) :]:
        figure.delaxes(ax)  # an odd count: the last row has one panel
    for index, (ax, (algo, group)) in enumerate(zip(axes, runs.items())):
        matrix = np.stack([smooth(r.returns[:budget], window) for r in group])
        mean, low, high = band(matrix)
        episodes = np.arange(1, budget + 1)
        ax.plot(episodes, mean, label=f"{algo} (mean of {len(group)} seeds)")
        ax.fill_between(episodes, low, high, alpha=0.3, label="95% CI")
        ax.axhline(summary["threshold"], color="gray", linestyle="--", linewidth=0.8, label="threshold")
        ax.set_title(f"({chr(ord('a') + index)}) {algo}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
        if index + columns >= len(runs):  # the lowest panel of its column
            ax.set_xlabel("episode")
            ax.xaxis.set_tick_params(labelbottom=True)
        if index % columns == 0:
            ax.set_ylabel(f"training return (moving avg {window})")
    figure.tight_layout()
    return figure


def plot_comparison(runs: dict[str, list[Run]], summary: dict, out: Path) -> list[Path]:
    """Fig. 8 a-d (return bands), mean robustness, cumulative collisions and violations."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    budget, window = summary["budget_episodes"], summary["window"]
    paths = [out / "fig8_returns.png"]
    returns_figure(runs, summary).savefig(paths[-1], dpi=100)

    figure, (rho_ax, coll_ax, viol_ax) = plt.subplots(1, 3, figsize=(14, 4))
    for algo, group in runs.items():
        episodes = np.arange(1, budget + 1)
        rho = np.stack([smooth(r.rho[:budget], window) for r in group])
        mean, low, high = band(rho)
        rho_ax.plot(episodes, mean, label=algo)
        rho_ax.fill_between(episodes, low, high, alpha=0.2)
        coll_ax.plot(episodes, np.stack([np.cumsum(r.collisions[:budget]) for r in group]).mean(axis=0), label=algo)
        viol_ax.plot(episodes, np.stack([np.cumsum(r.violation_rate[:budget]) for r in group]).mean(axis=0), label=algo)
    rho_ax.set_title("mean robustness per episode")
    coll_ax.set_title("cumulative collisions (mean over seeds)")
    viol_ax.set_title("cumulative violation rate (mean over seeds)")
    for ax in (rho_ax, coll_ax, viol_ax):
        ax.set_xlabel("episode")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    figure.tight_layout()
    paths.append(out / "fig_safety.png")
    figure.savefig(paths[-1], dpi=100)
    plt.close(figure)
    return paths


def write_report(out: Path, algos: Sequence[str], seeds: Sequence[int]) -> dict:
    """Aggregate the run folders of a comparison into ``summary.json``, figures and ``report.md``
    (refused while another process writes ``out``: :func:`~pomsrl.folder_claim.claim_folder`)."""
    runs = load_runs(out, algos, seeds)  # first: a folder without the finished runs is refused as it is
    with claim_folder(out, "pomsrl experiment compare (aggregating)"):
        return _write_report_files(out, runs, algos, seeds)


def _write_report_files(out: Path, runs: dict[str, list[Run]], algos: Sequence[str], seeds: Sequence[int]) -> dict:
    """summary.json, the figures and report.md of ``runs`` (the caller holds ``out``'s claim)."""
    baselines = json.loads((out / BASELINES_FILE).read_text()) if (out / BASELINES_FILE).exists() else {}
    summary = summarise(runs, baselines)
    summary["conclusion"] = conclusion(summary, len(seeds))
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    figures = plot_comparison(runs, summary, out)
    lines = [
        "# Algorithm comparison",
        "",
        f"{len(algos)} algorithms x {len(seeds)} seeds, {summary['budget_episodes']} training episodes each; "
        f"threshold {summary['threshold']:.4g} (definitions: `pomsrl/app/experiments/aggregate.py`).",
        "",
        _markdown_table(summary["rows"]),
        "",
        *(
            ["Baseline controllers on the same test episodes:", "", _markdown_table(summary["baselines"]), ""]
            if summary["baselines"]
            else []
        ),
        "Against DDPG (permutation tests):",
        "",
        _markdown_table(summary["tests"]) if summary["tests"] else "(no DDPG baseline in this comparison)",
        "",
        "## Conclusion",
        "",
        *summary["conclusion"],
        "",
        *[f"![{p.stem}]({p.name})" for p in figures],
        "",
    ]
    (out / "report.md").write_text("\n".join(lines))
    return summary


def _markdown_table(rows: Sequence[dict]) -> str:
    columns = list(rows[0])

    def cell(value: object) -> str:
        return f"{value:.3g}" if isinstance(value, float) else str(value)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(row[c]) for c in columns) + " |" for row in rows]
    return "\n".join(lines)
