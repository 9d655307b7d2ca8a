"""``pomsrl train``: the learners (:mod:`pomsrl.agents`) on the case study, one run or a pack of seeds."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING

from pomsrl.agents.algorithms import ALGORITHMS, BASELINE
from pomsrl.app.commands.simulate import add_step_timeout
from pomsrl.app.numbers import seed

if TYPE_CHECKING:
    from pomsrl.agents.config import RunConfig
    from pomsrl.agents.training import TrainResult


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pomsrl train`` to the top-level parser."""
    names = ", ".join(ALGORITHMS)
    train = subparsers.add_parser("train", help=f"train a DDPG-family agent ({names})")
    train.add_argument(
        "--algo", default=None, help=f"algorithm: one of {names} (default: the config's, else {BASELINE})"
    )
    train.add_argument(
        "--config", default=None, help="training config TOML, or the name of a shipped one (default: car_following)"
    )
    seeding = train.add_mutually_exclusive_group()
    seeding.add_argument("--seed", type=seed, default=None, help="root seed (overrides the config)")
    seeding.add_argument(
        "--seeds",
        type=seed_list,
        default=None,
        metavar="LIST",
        help="train one run per seed (e.g. 0,1,2,3) in this one process, as a pack whose updates are batched; "
        "the runs go to OUT/seed-N",
    )
    train.add_argument(
        "--out", type=Path, default=None, help="run folder, or a pack's folder (default: runs/<algo>-<time>)"
    )
    train.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help="continue the run in RUN_DIR from its last checkpoint (with its own config)",
    )
    train.add_argument(
        "--scenario", default=None, help="scenario: a shipped name or a TOML path (sets env.scenario of the config)"
    )
    train.add_argument(
        "--task",
        default=None,
        metavar="NAME_OR_PATH",
        help="train on a task file (docs/tasks.md; shipped: cartpole, car_following), env pomsrl/Task-v0; the config "
        "defaults to the task's [training] config",
    )
    train.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    add_step_timeout(train)
    train.set_defaults(handler=_train)


def _train(args: argparse.Namespace) -> int:
    import dataclasses

    from pomsrl.agents.config import load_config
    from pomsrl.agents.errors import AgentConfigError
    from pomsrl.agents.pack import member_folder, pack_of, resume_pack, train_pack
    from pomsrl.agents.training import resume, train
    from pomsrl.carfollowing.defaults import config_file

    if args.resume is not None:
        given = [
            flag
            for flag, value in (
                ("--algo", args.algo),
                ("--config", args.config),
                ("--seed", args.seed),
                ("--seeds", args.seeds),
                ("--out", args.out),
                ("--scenario", args.scenario),
                ("--task", args.task),
            )
            if value is not None
        ]
        if given:
            raise AgentConfigError(
                f"--resume continues a run with the config it was started with; drop {', '.join(given)}"
            )
        args.next_step = f"resume with pomsrl train --resume {args.resume}"
        if _supervised(args, []):
            return args.exit_status
        pack = pack_of(args.resume)
        results = [resume(args.resume)] if pack is None else resume_pack(*pack)
    else:
        if args.task is not None:
            if args.scenario is not None:
                raise AgentConfigError("--task names its own scenario (its [task] scenario); drop --scenario")
            cfg = with_task(args.task, args.config, args.algo, args.seed)
        else:
            cfg = load_config(config_file(args.config or "car_following"), args.algo, args.seed)
        if args.scenario is not None:
            cfg = with_scenario(cfg, args.scenario)
        if args.no_progress:
            cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, progress=False))
        out = args.out or Path("runs") / f"{cfg.algo}-{time.strftime('%Y%m%d-%H%M%S')}"
        resumable = out if args.seeds is None else member_folder(out, args.seeds[0])
        args.next_step = f"resume with pomsrl train --resume {resumable}"
        if _supervised(args, ["--out", str(out)]):
            return args.exit_status
        results = [train(cfg, out)] if args.seeds is None else train_pack(cfg, args.seeds, out)
    for result in results:
        print_result(result)
    return 0


def seed_list(text: str) -> list[int]:
    """``--seeds 0,1,2``: distinct non-negative seeds, at least one."""
    try:
        seeds = [int(item) for item in text.split(",") if item.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integer seeds, got {text!r}") from None
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"expected distinct seeds >= 0, at least one, got {text!r}")
    return seeds


def print_result(result: TrainResult) -> None:
    """What a finished run reached, and its chosen policy on the held-out test seeds."""
    print(
        f"{result.run_dir}: {result.episodes} episodes, {result.steps} steps, {result.updates} updates, "
        f"{result.shield_interventions} shield interventions, {result.wall_s:.0f} s"
    )
    chosen = f"validation at step {result.validation.get('step')}"
    if "confirm_return_mean" in result.validation:
        chosen += f", best of the confirmed candidates: {result.validation['confirm_return_mean']:.1f}"
    print(f"best policy ({chosen}), on the held-out test seeds:")
    print("  " + format_summary(result.evaluation))


def _supervised(args: argparse.Namespace, extra: list[str]) -> bool:
    """Run this command in a watched child (pomsrl.app.supervise) unless this is the child;
    True when it ran there (its status is in ``args.exit_status``)."""
    from pomsrl.app import supervise

    if args.step_timeout <= 0 or not args.entry_point or supervise.is_child():
        return False
    args.exit_status = supervise.run(
        "train", [*args.argv, *extra], args.step_timeout, lambda error: None, args.next_step
    )
    return True


def format_summary(summary: dict) -> str:
    """One line: return, robustness, violation rate and how the episodes ended."""
    line = (
        f"return {summary['return_mean']:.1f} ± {summary['return_std']:.1f}, rho {summary['rho_mean']:.3g}, "
        f"violation rate {summary['violation_rate']:.3g}, episodes {summary['episodes']:.0f}: "
        f"time limit {summary['time_limit']:.0f}, collisions {summary['collisions']:.0f}, "
        f"off-road {summary['off_road']:.0f}"
    )
    others = summary["terminations"] - summary["collisions"] - summary["off_road"] if "terminations" in summary else 0
    if others:  # a task's own ends (the cart-pole's pole_fell)
        line += f", other terminations {others:.0f}"
    if summary.get("failures"):
        line += f", failed {summary['failures']:.0f}"
    if "unshielded_return_mean" in summary:
        honest = {
            key.removeprefix("unshielded_"): value for key, value in summary.items() if key.startswith("unshielded_")
        }
        line += f" (shield interventions {summary['shield_interventions']:.0f}); without the shield: " + format_summary(
            {**honest, "failures": 0}
        )
    return line


def with_task(task: str, config: str | None, algo: str | None, seed: int | None) -> RunConfig:
    """The training config of ``pomsrl train --task``: ``config`` (default: the task's own
    ``[training] config``), its env the task's ``pomsrl/Task-v0``."""
    import dataclasses

    from pomsrl.agents.config import load_config
    from pomsrl.carfollowing.defaults import config_file
    from pomsrl.tasks import load_task

    loaded = load_task(task)
    cfg = load_config(config_file(config) if config is not None else loaded.required_training_config(), algo, seed)
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, **loaded.env_fields(cfg.env.kwargs)))


def with_scenario(cfg: RunConfig, scenario: str) -> RunConfig:
    """``cfg`` with ``env.kwargs.scenario`` set: a shipped scenario's name as given, a path made absolute."""
    import dataclasses

    from pomsrl.carfollowing.defaults import SCENARIOS_DIR, scenario_file

    path = scenario_file(scenario)  # refuses an unknown name or a missing file, listing the shipped ones
    value = scenario if path.parent == SCENARIOS_DIR and path.stem == scenario else str(path)
    env = dataclasses.replace(cfg.env, kwargs={**cfg.env.kwargs, "scenario": value})
    return dataclasses.replace(cfg, env=env)
