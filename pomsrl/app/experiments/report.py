"""``docs/results.md``: the experiments' figures, tables and conclusions, assembled from their folders.

Nothing in the report is typed by hand: every number comes from the ``summary.json`` files
that ``pomsrl experiment disturbance`` and ``pomsrl experiment compare`` write, and the
figures are theirs. Each section is written from the experiment's record beside the page
(:mod:`pomsrl.app.experiments.record`), so the page regenerates from the records alone;
rerunning the commands and then ``pomsrl experiment report`` renews them.
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Sequence
from pathlib import Path

from pomsrl.app.experiments.aggregate import ClaimState, claim_verdicts
from pomsrl.app.experiments.errors import ExperimentError
from pomsrl.app.experiments.provenance import commit, versions
from pomsrl.app.experiments.record import (
    COMPARE_FIGURES,
    COMPARE_FILES,
    DISTURBANCE_FIGURES,
    DISTURBANCE_FILES,
    Record,
    keep_record,
)
from pomsrl.app.experiments.references import REFERENCE_BASELINES

RECORDS = Path("results") / "data"
"""Where the records of a page's experiments live, relative to the page."""


def _figures(record: Path, names: Sequence[str], page_dir: Path) -> list[str]:
    """Markdown image lines for the figures ``record`` has, as links relative to the page."""
    return [
        f"![{record.name} {Path(name).stem}]({(record / name).relative_to(page_dir).as_posix()})"
        for name in names
        if (record / name).exists()
    ]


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


def _cost_record(records: Sequence[Record]) -> int:
    """The index of the comparison the paper's full scale is estimated from: the car-following one
    (a task's episodes differ) whose runs took the least time per episode. On a shared machine
    other work only adds to a run's time, so the fastest measurement is the least disturbed one
    (a comparison run beside another, or beside a test suite, measures the neighbour too)."""
    car_following = [i for i, record in enumerate(records) if not record.config.get("task") and record.walls]
    if not car_following:
        return len(records) - 1
    return min(car_following, key=lambda i: statistics.median(records[i].walls) / records[i].config["episodes"])


def full_scale(record: Record) -> list[str]:
    """How to run the paper's scale on a cluster, with this comparison's measured cost per run."""
    walls = record.walls
    episodes = record.config["episodes"]
    # the median: robust to a run whose time is only partly known (resumed before runs counted
    # the time of every process that trained them)
    per_run = statistics.median(walls) if walls else float("nan")
    per_episode = per_run / episodes
    total_h = per_episode * PAPER_EPISODES * PAPER_ALGOS * SEEDS_WANTED / 3600
    executor = record.config.get("executor", "local")
    return [
        "## The paper's full scale, on a cluster",
        "",
        f"The paper trains {PAPER_EPISODES} episodes per algorithm, once each, in CARLA. This comparison ran "
        f"{len(walls)} runs of {episodes} episodes through the `{executor}` executor at "
        f"{per_run / 60:.1f} min of one core per run (median; a pack's time shared among its runs; "
        f"{per_episode:.2f} s per episode of "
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
        "<!-- doc-test: skip it needs a Ray cluster of several hosts (HEAD names the head node); "
        "tests/app/test_ray_executor.py runs the same compare on a local Ray -->",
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


def _short_budget(replacements: dict[str, str]) -> list[str]:
    """The markers that let ``tests/test_docs.py`` run a command of the page on a small budget."""
    return [f'<!-- doc-test: replace "{old}" "{new}" -->' for old, new in replacements.items()]


DEFAULT_DISTURBANCE, DEFAULT_COMPARE = Path("runs/disturbance"), Path("runs/compare")
"""Where the experiments write by default; the report takes them when no folder is given."""


def _experiment_folder(given: Path | None, default: Path, what: str, option: str, left_out: list[str]) -> Path | None:
    """The folder of one experiment's section, or None (noted in ``left_out``) when it is left out.

    A folder the user named must hold results (naming one is asking for its section); the
    default folder is taken only if it has them, so that one experiment alone can be reported.
    """
    if given is not None:
        if not (given / "summary.json").exists():
            raise ExperimentError(f"{given} has no summary.json; run the experiment first (see docs/results.md)")
        return given
    if (default / "summary.json").exists():
        return default
    left_out.append(
        f"{what}: {default} has no summary.json (run `pomsrl experiment {option}` first, or give --{option} DIR)"
    )
    return None


def _disturbance_section(record: Record, page_dir: Path) -> tuple[str, list[str]]:
    """The commit the disturbance study ran at, and its section of the page."""
    disturbance, config, folder = record.summary, record.config, record.folder
    eps = ",".join(f"{e:g}" for e in config["eps"])
    seeds = ",".join(map(str, config["seeds"]))
    lines = [
        "## Disturbance study (Figs. 6 and 7)",
        "",
        *_short_budget({f"--eps {eps} --seeds {seeds}": "--eps 0,5 --seeds 1", f"--out {folder}": "--out {tmp}/d"}),
        "```sh",
        f"pomsrl experiment disturbance --eps {eps} --seeds {seeds} --disturb {config['disturb']} --out {folder}",
        "```",
        "",
        f"Default scenario, baseline IDM ego controller on the measured signals, disturbance on the "
        f"{config['disturb']} sensors uniform in [-eps, eps]; the safe distances "
        f"{'take' if config['monitor_knows_eps'] else 'ignore'} the worst case of the bound. "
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
        *_figures(record.path, DISTURBANCE_FIGURES, page_dir),
        "",
    ]
    return config.get("commit", "not recorded"), lines


def _compare_command(folder: Path, config: dict) -> str:
    """The ``pomsrl experiment compare`` line that produced (and resumes) ``folder``."""
    parts = [f"--algos {','.join(config['algos'])} --seeds {','.join(map(str, config['seeds']))}"]
    parts.append(f"--episodes {config['episodes']}")
    if config.get("scenario"):
        parts.append(f"--scenario {config['scenario']}")
    if config.get("task"):
        parts.append(f"--task {config['task']}")
    if config.get("seeds_per_process", 1) != 1:
        parts.append(f"--seeds-per-process {config['seeds_per_process']}")
    baselines = config.get("baselines")
    default = () if config.get("task") else REFERENCE_BASELINES
    if baselines is not None and tuple(baselines) != default:
        parts.append(f"--baselines {','.join(baselines) or 'none'}")
    return " ".join(parts)


_CRASH = (
    "a collision or leaving the road",
    "the task's own ends, the cart-pole's pole falling or cart leaving the track",
)
"""What a crash is in a comparison's legend: on the car-following environment, on a task."""


def _comparison_name(config: dict) -> tuple[str, str]:
    """A comparison's label (its scenario, or "task NAME": the task car_following is not the
    scenario) and its name on the page (with the budget: a scenario may be compared at several)."""
    task = config.get("task")
    label = f"task {Path(task).stem}" if task else config.get("scenario") or "car_following"
    return label, f"{label}, {config['episodes']} episodes"


def side_by_side(compares: Sequence[tuple[dict, dict]]) -> list[str]:
    """The section that sets the comparisons (``(compare.json, summary.json)`` each) next to each
    other: who crashed on the held-out test episodes, and each of the paper's claims."""
    names = [_comparison_name(config)[1] for config, _ in compares]
    controllers = list(dict.fromkeys(row["controller"] for _, summary in compares for row in summary["baselines"]))
    algos = list(dict.fromkeys(row["algo"] for _, summary in compares for row in summary["rows"]))
    rows: list[list[str]] = []
    for controller in controllers:
        cells = []
        for _, summary in compares:
            score = next((row for row in summary["baselines"] if row["controller"] == controller), None)
            cells.append(f"{score['eval_crashes']}/{score['episodes']}" if score else "n/a")
        rows.append([f"{controller}: test episodes with a crash", *cells])
    for algo in algos:
        cells = []
        for _, summary in compares:
            row = next((row for row in summary["rows"] if row["algo"] == algo), None)
            pct = (
                f" ({row['eval_return_pct_oracle'].split()[0]} % of the oracle)"
                if row and row.get("eval_return_pct_oracle")
                else ""
            )
            cells.append(f"{row['seeds_without_eval_crash']}{pct}" if row else "n/a")
        rows.append([f"{algo}: seeds without a test crash", *cells])
    verdicts = [claim_verdicts(summary) for _, summary in compares]
    for index, claim in enumerate(verdict.claim for verdict in verdicts[0]):
        cells = [
            v[index].state.cell
            if v[index].state is ClaimState.NOT_TESTED
            else f"{v[index].state.cell} (p {v[index].adjusted:.2g})"
            for v in verdicts
        ]
        rows.append([claim, *cells])
    return [
        "## The comparisons side by side",
        "",
        "One column per comparison below. Baselines: test episodes that ended in a crash (a collision or leaving "
        "the road). Algorithms: seeds whose best policy has no crash on any held-out test episode, unshielded, "
        "and its test return as % of the oracle's on the same episodes (on a task a crash is its own end, and "
        "there is no oracle). Claims: the verdict of the permutation test against DDPG, with its p-value "
        "Holm-corrected over the comparison's seven claims.",
        "",
        f"| | {' | '.join(names)} |",
        f"|---|{'---|' * len(names)}",
        *[f"| {' | '.join(row)} |" for row in rows],
        "",
    ]


def _compare_section(record: Record, page_dir: Path, full: bool) -> tuple[str, list[str]]:
    """The commits the comparison ran at, and its section of the page (with the full-scale
    estimate when ``full``: once per page)."""
    compare, config, folder = record.summary, record.config, record.folder
    task = config.get("task")
    scenario = task or config.get("scenario") or "car_following"
    runs = _compare_command(folder, config)
    if task:  # a task's own config at a test's budget; no car-following baseline applies
        tiny = "{repo}/tests/configs/tiny_task.toml"
        short = f"--algos ddpg,pom-sddpg --seeds 1 --episodes 2 --task {task} --config {tiny}"
    else:
        where = f" --scenario {scenario}" if config.get("scenario") else ""
        short = f"--algos ddpg,pom-sddpg --seeds 1 --episodes 2{where} --baselines idm"
    _, name = _comparison_name(config)
    lines = [
        f"## Algorithm comparison: {name} (Fig. 8)",
        "",
        *_short_budget({runs: short, f"--out {folder}": "--out {tmp}/c"}),
        "```sh",
        f"pomsrl experiment compare {runs} --out {folder}",
        "```",
        "",
        f"{'Task' if task else 'Scenario'} `{scenario}`; {len(config['algos'])} algorithms x "
        f"{len(config['seeds'])} seeds; budget "
        f"{config['episodes']} full-length episodes of training steps per run, "
        f"{compare['budget_episodes']} episodes common to all runs; return threshold {compare['threshold']:.4g} "
        "(definitions in `pomsrl/app/experiments/aggregate.py`). `eval_*`: the best policy of each run on the "
        "held-out test episodes, unshielded (the runs train without a shield); `shielded_*`: the same policy "
        f"and episodes under the car-following shield{' (n/a: a task has none)' if task else ''}; "
        "`eval_crashes`: test episodes ended by a crash (an episode ended by a termination, here and in "
        f"`train_collisions`: {_CRASH[bool(task)]}); `seeds_without_*`: runs with no crash on any test episode; "
        "`seeds_all_time_limit`: runs whose every test episode ran to the time limit; `train_collisions`: "
        "training episodes ended by a crash.",
        "",
        *_table(compare["rows"], list(compare["rows"][0])),
        "",
        *(
            [
                "Baseline controllers on the same test episodes:",
                "",
                *_table(compare["baselines"], list(compare["baselines"][0])),
                "",
            ]
            if compare.get("baselines")
            else []
        ),
        "Against DDPG (two-sided permutation tests on the difference of means):",
        "",
        *(_table(compare["tests"], list(compare["tests"][0])) if compare["tests"] else ["(no DDPG baseline)"]),
        "",
        f"### Conclusion: {name}",
        "",
        *compare["conclusion"],
        "",
        *_figures(record.path, COMPARE_FIGURES, page_dir),
        "",
        *(full_scale(record) if full else []),
    ]
    return ", ".join(config.get("commits", [config.get("commit", "not recorded")])), lines


def write_results(
    disturbance_dir: Path | None, compare_dirs: Sequence[Path] | None, out: Path
) -> tuple[Path, list[str]]:
    """Assemble ``out`` (a markdown file) and its figure folder next to it, from the experiments
    that have results: a folder given must have them, one not given (None) is looked for in
    :data:`DEFAULT_DISTURBANCE` / :data:`DEFAULT_COMPARE`. Several comparisons (one per
    scenario) give one section each. Returns the page and, per section left out, why (the page
    says it too)."""
    left_out: list[str] = []
    disturbance_dir = _experiment_folder(
        disturbance_dir, DEFAULT_DISTURBANCE, "the disturbance study", "disturbance", left_out
    )
    compares = [
        folder
        for given in (list(compare_dirs) if compare_dirs else [None])
        if (folder := _experiment_folder(given, DEFAULT_COMPARE, "the algorithm comparison", "compare", left_out))
    ]
    if disturbance_dir is None and not compares:
        raise ExperimentError(f"nothing to report: {'; '.join(left_out)}")
    page_dir = out.parent
    names = [_record_name(folder) for folder in compares]
    for name in {name for name in names if names.count(name) > 1}:
        given = ", ".join(str(folder) for folder, other in zip(compares, names, strict=True) if other == name)
        raise ExperimentError(
            f"the comparisons {given} are both {name.removeprefix('compare_')} (scenario or task, and budget): "
            "one page holds one section of each; give one of them"
        )
    disturbance = (
        None
        if disturbance_dir is None
        else keep_record(disturbance_dir, DISTURBANCE_FILES, page_dir / RECORDS / "disturbance")
    )
    records = [
        keep_record(folder, COMPARE_FILES, page_dir / RECORDS / name)
        for folder, name in zip(compares, names, strict=True)
    ]
    commits, sections = [], []
    if len(records) > 1:
        sections += side_by_side([(record.config, record.summary) for record in records])
    if disturbance is not None:
        ran_at, lines = _disturbance_section(disturbance, page_dir)
        commits.append(f"disturbance `{ran_at}` (`config.json`)")
        sections += lines
    estimate = _cost_record(records)
    for index, record in enumerate(records):
        ran_at, lines = _compare_section(record, page_dir, full=index == estimate)
        commits.append(f"comparison {record.folder.name} `{ran_at}` (`compare.json`)")
        sections += lines
    lines = [
        "# Results: reproducing the paper's experiments",
        "",
        f"Generated by `pomsrl experiment report` from the records in `{RECORDS.as_posix()}/` beside this page "
        "(the small files of the folders that the commands below wrote); do not edit by hand. "
        f"Report generated at commit `{commit()}`; each experiment records the commit it ran at in its "
        f"folder: {', '.join(commits)}. {versions()}. The page regenerates from its records alone:",
        "",
        *_regenerate(disturbance, records, out),
        "",
        *[f"Left out {reason}." for reason in left_out],
        *([""] if left_out else []),
        *sections,
    ]
    out.write_text("\n".join(lines))
    return out, left_out


def _record_name(folder: Path) -> str:
    """The name of a comparison's record: its scenario or task and its budget, like its section."""
    config = json.loads((folder / "compare.json").read_text())
    label, _ = _comparison_name(config)
    return f"compare_{label.replace(' ', '_')}_{config['episodes']}"


def _regenerate(disturbance: Record | None, records: list[Record], out: Path) -> list[str]:
    """The ``pomsrl experiment report`` command that writes the page again from its records
    (run by tests/test_docs.py into a scratch folder, from the checkout's records)."""
    options = ([f"--disturbance {disturbance.path}"] if disturbance is not None else []) + [
        f"--compare {record.path}" for record in records
    ]
    data = out.parent / RECORDS
    # a page in the checkout names its records relative to it; the test runs from a scratch folder
    in_checkout = {} if data.is_absolute() else {str(data): f"{{repo}}/{data}"}
    return [
        *_short_budget({**in_checkout, f"--out {out}": "--out {tmp}/results.md"}),
        "```sh",
        f"pomsrl experiment report {' '.join(options)} --out {out}",
        "```",
    ]
