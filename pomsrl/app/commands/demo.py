"""``pomsrl demo``: the three processes of a distributed run in one command (:mod:`pomsrl.app.demo`)."""

from __future__ import annotations

import argparse

from pomsrl.app.demo import POLICIES
from pomsrl.app.numbers import positive_int, seed


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pomsrl demo`` to the top-level parser."""
    demo = subparsers.add_parser("demo", help="start monitor and cosim processes, run a short session over Zenoh")
    demo.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    demo.add_argument("--episodes", type=positive_int, default=3, help="episodes to run (default: 3)")
    demo.add_argument("--seed", type=seed, default=0, help="seed of the first episode (default: 0)")
    demo.add_argument(
        "--policy",
        default=None,
        choices=POLICIES,
        help="idm (car following) or random baseline, or agent (default: agent with --agent, "
        "else random with --task, else idm)",
    )
    demo.add_argument(
        "--agent",
        default="",
        metavar="RUN_DIR",
        help="drive the ego with the best policy of this training run, or of a shipped one by name "
        "(pom-sddpg: trained with the car_following config)",
    )
    where = demo.add_mutually_exclusive_group()
    where.add_argument(
        "--scenario",
        default=None,
        help="car-following scenario the cosim process runs: a shipped name (e.g. tailgater) or a TOML path "
        "(default: the agent's, else car_following)",
    )
    where.add_argument(
        "--task",
        default="",
        metavar="NAME_OR_PATH",
        help="run a task instead of car following: a shipped name (cartpole, car_following) or a task file "
        "(docs/tasks.md); an agent trained on a task runs on it without this",
    )
    demo.set_defaults(handler=_demo)


def _demo(args: argparse.Namespace) -> int:
    from pomsrl.app.demo import DemoConfig, run_demo
    from pomsrl.carfollowing.defaults import scenario_file

    policy = args.policy or ("agent" if args.agent else "random" if args.task else "idm")
    summary = run_demo(
        DemoConfig(
            out=args.out,
            episodes=args.episodes,
            seed=args.seed,
            policy=policy,
            agent=args.agent,
            task=args.task,
            env={} if args.scenario is None else {"scenario": str(scenario_file(args.scenario))},
        )
    )
    for row in summary["episodes"]:
        print(
            f"episode {row['episode']} (seed {row['seed']}): {row['steps']} steps, return {row['return']:.1f}, "
            f"min rho {row['min_rho']:.2f}, {row['violation_steps']} violating steps, ended by {row['ended_by']}"
        )
    print(
        f"step over Zenoh: p50 {summary['step_us']['p50']:.0f} us, p99 {summary['step_us']['p99']:.0f} us; "
        f"services stopped: " + ", ".join(f"{name} exit {s['exit_code']}" for name, s in summary["services"].items())
    )
    print(f"wrote {args.out}/ (config.toml, episodes.csv, steps.csv, summary.json, logs/) in {summary['wall_s']:.1f} s")
    return 0
