"""``pomsrl train`` and ``pomsrl evaluate``: the learners (:mod:`pomsrl.agents`) on the case study."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the training and evaluation subcommands to the top-level parser."""
    train = subparsers.add_parser("train", help="train a DDPG-family agent (ddpg, rrs-sddpg, rper-sddpg, pom-sddpg)")
    train.add_argument("--algo", default=None, help="algorithm name (default: the config's, else ddpg)")
    train.add_argument(
        "--config", default=None, help="training config TOML, or the name of a shipped one (default: car_following)"
    )
    train.add_argument("--seed", type=int, default=None, help="root seed (overrides the config)")
    train.add_argument("--out", type=Path, default=None, help="run folder (default: runs/<algo>-<time>)")
    train.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help="continue the run in RUN_DIR from its last checkpoint (with its own config)",
    )
    train.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    train.set_defaults(handler=_train)

    evaluate = subparsers.add_parser("evaluate", help="evaluate a trained run's deterministic policy")
    evaluate.add_argument("run_dir", type=Path, help="run folder written by pomsrl train")
    evaluate.add_argument("--episodes", type=int, default=None, help="episodes (default: the config's eval_episodes)")
    evaluate.set_defaults(handler=_evaluate)


def _train(args: argparse.Namespace) -> int:
    import dataclasses

    from pomsrl.agents.config import load_config
    from pomsrl.agents.errors import AgentConfigError
    from pomsrl.agents.training import resume, train
    from pomsrl.carfollowing.defaults import config_file

    if args.resume is not None:
        given = [
            flag
            for flag, value in (
                ("--algo", args.algo),
                ("--config", args.config),
                ("--seed", args.seed),
                ("--out", args.out),
            )
            if value is not None
        ]
        if given:
            raise AgentConfigError(
                f"--resume continues a run with the config it was started with; drop {', '.join(given)}"
            )
        result = resume(args.resume)
    else:
        cfg = load_config(config_file(args.config or "car_following"), args.algo, args.seed)
        if args.no_progress:
            cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, progress=False))
        out = args.out or Path("runs") / f"{cfg.algo}-{time.strftime('%Y%m%d-%H%M%S')}"
        result = train(cfg, out)
    evaluation = result.evaluation
    print(
        f"{result.run_dir}: {result.episodes} episodes, {result.steps} steps, {result.updates} updates, "
        f"{result.shield_interventions} shield interventions"
    )
    print(
        f"evaluation: return {evaluation['return_mean']:.1f} ± {evaluation['return_std']:.1f}, "
        f"rho {evaluation['rho_mean']:.3g}, violation rate {evaluation['violation_rate']:.3g}, "
        f"collisions {evaluation['collisions']:.0f}"
    )
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from pomsrl.agents.plots import plot_trajectories
    from pomsrl.agents.training import load_agent

    trainer, _ = load_agent(args.run_dir)
    trajectories: list = []
    rows, summary = trainer.evaluate(args.episodes, trajectories)
    path = args.run_dir / "evaluation.json"
    path.write_text(json.dumps({"summary": summary, "episodes": rows}, indent=2))
    plot = plot_trajectories(
        trajectories,
        args.run_dir / "evaluation.png",
        f"{trainer.cfg.algo} on {trainer.cfg.env.id}: evaluation episodes",
    )
    for row in rows:
        print(
            f"episode {row['episode']:3d}: return {row['return']:9.2f}  length {row['length']}  "
            f"rho {row['rho_mean']:.3g}  collisions {row['collisions']}"
        )
    print(
        f"mean return {summary['return_mean']:.2f} ± {summary['return_std']:.2f} over "
        f"{summary['episodes']:.0f} episodes; wrote {path} and {plot}"
    )
    return 0
