"""``pomsrl experiment disturbance`` (Figs. 6-7) and ``pomsrl experiment compare`` (Fig. 8)."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING

from pomsrl.agents.algorithms import ALGORITHMS
from pomsrl.app.commands.evaluate import baseline_list
from pomsrl.app.experiments.errors import ExperimentError
from pomsrl.app.experiments.references import REFERENCE_BASELINES
from pomsrl.app.numbers import non_negative_int, positive_int

if TYPE_CHECKING:
    from pomsrl.app.experiments.executors import Executor


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _baselines(text: str) -> tuple[str, ...]:
    """``--baselines idm,oracle`` (each a known baseline) or ``none``."""
    return () if text.strip() == "none" else tuple(baseline_list(text))


def _seeds(text: str) -> tuple[int, ...]:
    """``5`` means seeds 0..4; ``3,7,9`` lists them. At least one seed, none negative: the
    aggregation needs a run per algorithm, and the generators refuse negative seeds."""
    try:
        seeds = tuple(int(x) for x in text.split(",") if x.strip()) if "," in text else tuple(range(int(text)))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a count or comma-separated seeds, got {text!r}") from None
    if not seeds:
        raise argparse.ArgumentTypeError(
            f"expected at least 1 seed, got {text!r}: give a count (5 = seeds 0..4) or seeds (0,3,7)"
        )
    if min(seeds) < 0:
        raise argparse.ArgumentTypeError(f"seeds are >= 0, got {text!r}")
    return seeds


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pomsrl experiment ...``."""
    experiment = subparsers.add_parser("experiment", help="reproduce the paper's experiments")
    kinds = experiment.add_subparsers(dest="experiment", metavar="EXPERIMENT", required=True)

    disturbance = kinds.add_parser("disturbance", help="the same scenario under each sensor disturbance bound")
    disturbance.add_argument(
        "--eps",
        type=_floats,
        default=(0.0, 1.0, 5.0, 10.0, 15.0),
        help="disturbance bounds, comma-separated (default 0,1,5,10,15)",
    )
    disturbance.add_argument(
        "--seeds", type=_seeds, default=tuple(range(5)), help="seed count or comma-separated seeds (default 5)"
    )
    disturbance.add_argument("--disturb", default="distance", help="sensors disturbed: distance, speed or both")
    disturbance.add_argument(
        "--monitor-ignores-eps", action="store_true", help="safe distances without the worst case of the disturbance"
    )
    disturbance.add_argument("--controller", default="idm", help="baseline ego controller (idm or constant)")
    disturbance.add_argument("--out", type=Path, default=Path("runs/disturbance"), help="study folder")
    _executor_arguments(disturbance)
    disturbance.set_defaults(handler=_disturbance)

    compare = kinds.add_parser("compare", help="train every algorithm over the same seeds and compare them")
    compare.add_argument(
        "--algos",
        default=",".join(ALGORITHMS),
        help=f"comma-separated algorithms, of {', '.join(ALGORITHMS)} (default: all)",
    )
    compare.add_argument("--seeds", type=_seeds, default=tuple(range(5)), help="seed count or list (default 5)")
    compare.add_argument("--episodes", type=positive_int, default=60, help="training episodes per run (default 60)")
    compare.add_argument(
        "--config", type=Path, default=None, help="shared training config (default: the shipped car_following)"
    )
    compare.add_argument(
        "--scenario",
        default=None,
        help="scenario every run trains on: a shipped name or a path (default: the config's)",
    )
    compare.add_argument(
        "--task",
        default=None,
        metavar="NAME_OR_PATH",
        help="task file every run trains on (docs/tasks.md; shipped: cartpole, car_following); the config "
        "defaults to the task's [training] config and the baselines to none",
    )
    compare.add_argument(
        "--jobs", type=non_negative_int, default=0, help="parallel runs of the local executor (default: CPU cores)"
    )
    compare.add_argument(
        "--seeds-per-process",
        type=positive_int,
        default=10,
        metavar="K",
        help="train up to K seeds of an algorithm in one process, their updates batched (default: 10, the fastest "
        "measured; 1 trains each alone)",
    )
    compare.add_argument(
        "--baselines",
        type=_baselines,
        default=None,
        metavar="LIST",
        help=f"baselines scored on the runs' test episodes (default {','.join(REFERENCE_BASELINES)}, none with "
        "--task; none for none)",
    )
    _executor_arguments(compare)
    compare.add_argument("--aggregate-only", action="store_true", help="only rebuild the report from the run folders")
    compare.add_argument("--out", type=Path, default=Path("runs/compare"), help="comparison folder")
    compare.set_defaults(handler=_compare)

    report = kinds.add_parser(
        "report",
        help="assemble docs/results.md from the experiments' folders (or their records in docs/results/data/)",
    )
    report.add_argument(
        "--disturbance",
        type=Path,
        default=None,
        help="disturbance study folder or its record (default: runs/disturbance, left out if it has no results)",
    )
    report.add_argument(
        "--compare",
        type=Path,
        action="append",
        default=None,
        help="comparison folder or its record, repeatable: one section each, e.g. one per scenario "
        "(default: runs/compare, left out if it has none)",
    )
    report.add_argument("--out", type=Path, default=Path("docs/results.md"), help="markdown file to write")
    report.set_defaults(handler=_report)


def _executor_arguments(parser: argparse.ArgumentParser) -> None:
    from pomsrl.app.experiments.executors import EXECUTORS

    parser.add_argument(
        "--executor",
        default="local",
        choices=EXECUTORS,
        help="where the runs execute: this machine (default) or a Ray cluster (pip install 'pomsrl[ray]')",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="Ray cluster address HOST:PORT of its head (`ray start --head`); default: a local Ray",
    )


def _make_executor(args: argparse.Namespace, jobs: int) -> Executor:
    from pomsrl.app.experiments.executors import make_executor

    return make_executor(args.executor, jobs, args.address)


def _disturbance(args: argparse.Namespace) -> int:
    from pomsrl.app.experiments.disturbance import DisturbanceConfig, run_disturbance_study

    config = DisturbanceConfig(
        eps=args.eps,
        seeds=args.seeds,
        disturb=args.disturb,
        monitor_knows_eps=not args.monitor_ignores_eps,
        controller=args.controller,
    )
    executor = None if args.executor == "local" else _make_executor(args, 1)
    rows = run_disturbance_study(config, args.out, executor=executor)
    print(
        f"{'eps':>6}  {'violating':>9}  {'first violation [s] (95% CI)':>30}  {'min rho [m] (95% CI)':>28}  collisions"
    )
    for row in rows:
        print(
            f"{row['eps']:6g}  {row['violating_episodes']:4d}/{row['episodes']:<4d}  {row['first_violation_s']:>30}  "
            f"{row['min_rho']:>28}  {row['collisions']}"
        )
    print(f"wrote {args.out}/ (fig6_gaps.png, fig7_monitoring.png, table.csv, summary.json, traces.npz)")
    return 0


def _compare(args: argparse.Namespace) -> int:
    from pomsrl.app.experiments.aggregate import write_report
    from pomsrl.app.experiments.compare import DEFAULT_CONFIG, CompareConfig, run_comparison

    algos = tuple(a.strip() for a in args.algos.split(",") if a.strip())
    config_path, baselines = args.config or DEFAULT_CONFIG, args.baselines
    if args.task is not None:
        from pomsrl.tasks import load_task

        task = load_task(args.task)
        config_path = args.config or task.required_training_config()
        if baselines:
            raise ExperimentError(
                f"the baselines ({', '.join(baselines)}) are car-following controllers; a task trains without them "
                "(drop --baselines)"
            )
    config = CompareConfig(
        algos=algos,
        seeds=args.seeds,
        episodes=args.episodes,
        config=str(config_path),
        jobs=args.jobs,
        executor=args.executor,
        seeds_per_process=args.seeds_per_process,
        scenario=args.scenario,
        task=args.task,
        baselines=REFERENCE_BASELINES if baselines is None and args.task is None else baselines or (),
    )
    if not args.aggregate_only:
        run_comparison(config, args.out, _make_executor(args, args.jobs or os.cpu_count() or 1))
    summary = write_report(args.out, algos, args.seeds)
    for row in summary["rows"]:
        print(
            f"{row['algo']:>11}: episodes to threshold {row['episodes_to_threshold']} (reached {row['reached']}), "
            f"final eval return {row['final_eval_return']}, training collisions {row['train_collisions']}"
        )
    print("\n".join(summary["conclusion"]))
    print(f"wrote {args.out}/report.md, summary.json, fig8_returns.png, fig_safety.png")
    return 0


def _report(args: argparse.Namespace) -> int:
    from pomsrl.app.experiments.report import write_results

    path, left_out = write_results(args.disturbance, args.compare, args.out)
    for reason in left_out:
        print(f"left out {reason}")
    print(f"wrote {path} and its figures in {path.parent / 'results'}/")
    return 0
