"""``docs/results.md``: the experiments' figures, tables and conclusions, assembled from run folders.

Nothing in the report is typed by hand: every number comes from the ``summary.json`` files
that ``pomsrl experiment disturbance`` and ``pomsrl experiment compare`` write, and the
figures are copied from their folders. Rerunning those commands and then
``pomsrl experiment report`` regenerates the page.
"""

from __future__ import annotations

import json
import shutil
import statistics
from pathlib import Path

from pomsrl.app.experiments.errors import ExperimentError
from pomsrl.app.experiments.provenance import commit, versions


def _copy_figures(source: Path, names: list[str], target: Path, prefix: str) -> list[str]:
    target.mkdir(parents=True, exist_ok=True)
    copied = []
    for name in names:
        if (source / name).exists():
            shutil.copyfile(source / name, target / f"{prefix}{name}")
            copied.append(f"{target.name}/{prefix}{name}")
    return copied


def _table(rows: list[dict], columns: list[str]) -> list[str]:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in rows:
        lines.append(
            "| " + " | ".join(f"{row[c]:.3g}" if isinstance(row[c], float) else str(row[c]) for c in columns) + " |"
        )
    return lines


def disturbance_conclusion(rows: list[dict]) -> list[str]:
    """The paper's Fig. 7 claims, checked on the table: robustness shrinks and the verdict
    turns false earlier as eps grows."""
    eps = [row["eps"] for row in rows]
    rho = [row["min_rho_mean"] for row in rows]
    first = [row["first_violation_mean_s"] for row in rows]
    shrinks = all(b < a for a, b in zip(rho, rho[1:]))
    earlier = all(b <= a for a, b in zip(first, first[1:]))
    lines = [
        f"- Robustness shrinks as eps grows: **{'confirmed' if shrinks else 'not confirmed'}** "
        f"(mean minimum robustness {', '.join(f'{r:.3g}' for r in rho)} m for eps {', '.join(f'{e:g}' for e in eps)}).",
        f"- The Boolean verdict turns false earlier as eps grows: **{'confirmed' if earlier else 'not confirmed'}** "
        f"(mean first violation, an episode without one counted at its end: "
        f"{', '.join(f'{t:.3g} s at eps {e:g}' for e, t in zip(eps, first))}; "
        f"{sum(row['violating_episodes'] for row in rows)} of {sum(row['episodes'] for row in rows)} "
        "episodes violate somewhere).",
    ]
    return lines


PAPER_EPISODES, PAPER_ALGOS, SEEDS_WANTED = 5000, 4, 5


def full_scale(compare_dir: Path, compare_config: dict) -> list[str]:
    """How to run the paper's scale on a cluster, with this comparison's measured cost per run."""
    walls = [json.loads(done.read_text())["wall_s"] for done in sorted(compare_dir.glob("*/seed-*/done.json"))]
    episodes = compare_config["episodes"]
    # the median: robust to a run whose time is only partly known (resumed before runs counted
    # the time of every process that trained them)
    per_run = statistics.median(walls) if walls else float("nan")
    per_episode = per_run / episodes
    total_h = per_episode * PAPER_EPISODES * PAPER_ALGOS * SEEDS_WANTED / 3600
    executor = compare_config.get("executor", "local")
    return [
        "## The paper's full scale, on a cluster",
        "",
        f"The paper trains {PAPER_EPISODES} episodes per algorithm, once each, in CARLA. This comparison ran "
        f"{len(walls)} runs of {episodes} episodes through the `{executor}` executor at "
        f"{per_run / 60:.1f} min per run (median) on one core ({per_episode:.2f} s per episode of "
        f"300 steps, training and validation included). {PAPER_ALGOS} algorithms x {SEEDS_WANTED} seeds x "
        f"{PAPER_EPISODES} episodes would take about **{total_h:.0f} CPU-hours**: {total_h / 2:.0f} h on this "
        f"2-core machine, {total_h / 20:.1f} h on a cluster with 20 free cores (one run per core).",
        "",
        "Every (algorithm, seed) run is one Ray task of one CPU (`pip install 'pomsrl[ray]'`); a task whose",
        "worker dies is rescheduled and its run resumes from its last checkpoint with the same numbers; a failed",
        "run is reported with its log and the others go on; rerunning the command after the driver died skips",
        "the finished runs. With a shared folder (NFS) the runs write there; otherwise each run's result files",
        "are sent back to the driver. On the head node, then on every other node:",
        "",
        "```sh",
        "ray start --head --port 6379 --num-cpus $(nproc) --include-dashboard=false --disable-usage-stats",
        "ray start --address HEAD:6379 --num-cpus $(nproc) --disable-usage-stats",
        f"pomsrl experiment compare --episodes {PAPER_EPISODES} --seeds {SEEDS_WANTED} --executor ray "
        "--address HEAD:6379 --out /shared/compare",
        "pomsrl experiment report --compare /shared/compare",
        "```",
        "",
        "or bring the nodes up with Ray's cluster launcher from the example `docs/ray-cluster.yaml`",
        "(`ray up docs/ray-cluster.yaml`, then the `compare` command on the head). Progress prints runs",
        "done, running, queued and failed, with an ETA.",
        "",
    ]


def write_results(disturbance_dir: Path, compare_dir: Path, out: Path) -> Path:
    """Assemble ``out`` (a markdown file) and its figure folder next to it."""
    for folder in (disturbance_dir, compare_dir):
        if not (folder / "summary.json").exists():
            raise ExperimentError(f"{folder} has no summary.json; run the experiment first (see docs/results.md)")
    figures_dir = out.parent / "results"
    disturbance = json.loads((disturbance_dir / "summary.json").read_text())
    disturbance_config = json.loads((disturbance_dir / "config.json").read_text())
    compare = json.loads((compare_dir / "summary.json").read_text())
    compare_config = json.loads((compare_dir / "compare.json").read_text())
    eps = ",".join(f"{e:g}" for e in disturbance_config["eps"])
    compare_commits = ", ".join(compare_config.get("commits", [compare_config.get("commit", "not recorded")]))
    lines = [
        "# Results: reproducing the paper's experiments",
        "",
        "Generated by `pomsrl experiment report` from the run folders of the commands below; do not edit by hand.",
        f"Report generated at commit `{commit()}`; each experiment records the commit it ran at in its "
        f"folder (`config.json`, `compare.json`): disturbance `{disturbance_config.get('commit', 'not recorded')}`, "
        f"comparison `{compare_commits}`. {versions()}.",
        "",
        "## Disturbance study (Figs. 6 and 7)",
        "",
        "```sh",
        f"pomsrl experiment disturbance --eps {eps} --seeds {','.join(map(str, disturbance_config['seeds']))} "
        f"--disturb {disturbance_config['disturb']} --out {disturbance_dir}",
        "```",
        "",
        f"Default scenario, baseline IDM ego controller on the measured signals, disturbance on the "
        f"{disturbance_config['disturb']} sensors uniform in [-eps, eps]; the safe distances "
        f"{'take' if disturbance_config['monitor_knows_eps'] else 'ignore'} the worst case of the bound. "
        f"First violation time (an episode without one counts at its end, 30 s) and minimum robustness: "
        f"mean and 95% bootstrap CI over seeds. A violation at t = 0 means the randomised start "
        f"(front and rear gaps) is already below the safe distance.",
        "",
        *_table(
            disturbance["rows"], ["eps", "episodes", "violating_episodes", "first_violation_s", "min_rho", "collisions"]
        ),
        "",
        *disturbance_conclusion(disturbance["rows"]),
        "",
        *[
            f"![{Path(p).stem}]({p})"
            for p in _copy_figures(
                disturbance_dir, ["fig6_gaps.png", "fig7_monitoring.png"], figures_dir, "disturbance_"
            )
        ],
        "",
        "## Algorithm comparison (Fig. 8)",
        "",
        "```sh",
        f"pomsrl experiment compare --algos {','.join(compare_config['algos'])} "
        f"--seeds {','.join(map(str, compare_config['seeds']))} --episodes {compare_config['episodes']} "
        f"--out {compare_dir}",
        "```",
        "",
        f"{len(compare_config['algos'])} algorithms x {len(compare_config['seeds'])} seeds; budget "
        f"{compare_config['episodes']} full-length episodes of training steps per run, "
        f"{compare['budget_episodes']} episodes common to all runs; return threshold {compare['threshold']:.4g} "
        "(definitions in `pomsrl/experiments/aggregate.py`).",
        "",
        *_table(compare["rows"], list(compare["rows"][0])),
        "",
        "Against DDPG (two-sided permutation tests on the difference of means):",
        "",
        *(_table(compare["tests"], list(compare["tests"][0])) if compare["tests"] else ["(no DDPG baseline)"]),
        "",
        "### Conclusion",
        "",
        *compare["conclusion"],
        "",
        *[
            f"![{Path(p).stem}]({p})"
            for p in _copy_figures(compare_dir, ["fig8_returns.png", "fig_safety.png"], figures_dir, "compare_")
        ],
        "",
        *full_scale(compare_dir, compare_config),
    ]
    out.write_text("\n".join(lines))
    return out
