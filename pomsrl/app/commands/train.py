"""``pomsrl train`` and ``pomsrl evaluate``: the learners (:mod:`pomsrl.agents`) on the case study."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, cast

from pomsrl.app.commands.simulate import add_step_timeout
from pomsrl.carfollowing.controllers import BASELINES

if TYPE_CHECKING:
    from collections.abc import Callable

    import gymnasium as gym

    from pomsrl.agents.config import RunConfig
    from pomsrl.agents.plots import ActionAxis
    from pomsrl.agents.training import TrainResult


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the training and evaluation subcommands to the top-level parser."""
    train = subparsers.add_parser("train", help="train a DDPG-family agent (ddpg, rrs-sddpg, rper-sddpg, pom-sddpg)")
    train.add_argument("--algo", default=None, help="algorithm name (default: the config's, else ddpg)")
    train.add_argument(
        "--config", default=None, help="training config TOML, or the name of a shipped one (default: car_following)"
    )
    seed = train.add_mutually_exclusive_group()
    seed.add_argument("--seed", type=int, default=None, help="root seed (overrides the config)")
    seed.add_argument(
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
    train.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    add_step_timeout(train)
    train.set_defaults(handler=_train)

    evaluate = subparsers.add_parser(
        "evaluate", help="evaluate a trained run's deterministic policy (or the baselines alone) on the held-out seeds"
    )
    evaluate.add_argument(
        "run_dir",
        nargs="?",
        default=None,
        metavar="POLICY",
        help="run folder written by pomsrl train, or a shipped policy by name (pom-sddpg); "
        "without one, the baselines alone are scored",
    )
    evaluate.add_argument(
        "--out",
        type=Path,
        default=None,
        help="where evaluation.json and .png go (default: the run folder; runs/evaluate-NAME for a shipped policy; "
        f"{BASELINES_OUT} without a policy)",
    )
    evaluate.add_argument(
        "--scenario",
        default=None,
        help="evaluate on this scenario (a shipped name or a TOML path) instead of the run's (default config's)",
    )
    evaluate.add_argument(
        "--seeds",
        type=seed_list,
        default=None,
        metavar="LIST",
        help="which held-out episodes (e.g. 0,3,7: episode j resets with eval_episode_seed(eval_seed, j); "
        "default 0..episodes-1)",
    )
    evaluate.add_argument(
        "--clauses",
        action="store_true",
        help="per top-level clause of the spec, on how many samples it determines rho (printed and in evaluation.json)",
    )
    evaluate.add_argument("--episodes", type=int, default=None, help="episodes (default: the config's eval_episodes)")
    evaluate.add_argument(
        "--last",
        action="store_true",
        help="the policy at the end of training instead of the best one on the validation seeds",
    )
    evaluate.add_argument(
        "--baseline",
        action="append",
        type=baseline_list,
        default=[],
        metavar="NAME[,NAME]",
        help=f"also score these baseline controllers on the same seeds and reward ({', '.join(BASELINES)}; "
        "repeatable or a comma list)",
    )
    evaluate.set_defaults(handler=_evaluate)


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


BASELINES_OUT = "runs/evaluate-baselines"
"""Where ``pomsrl evaluate`` without a policy writes by default."""


def baseline_list(text: str) -> list[str]:
    """``--baseline idm,stop``: baseline names, each one of :data:`BASELINES`."""
    names = [item.strip() for item in text.split(",") if item.strip()]
    unknown = [name for name in names if name not in BASELINES]
    if not names or unknown:
        raise argparse.ArgumentTypeError(
            f"unknown baseline {', '.join(unknown) or repr(text)}; choose from {', '.join(BASELINES)}"
        )
    return names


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


def with_scenario(cfg: RunConfig, scenario: str) -> RunConfig:
    """``cfg`` with ``env.kwargs.scenario`` set: a shipped scenario's name as given, a path made absolute."""
    import dataclasses

    from pomsrl.carfollowing.defaults import SCENARIOS_DIR, scenario_file

    path = scenario_file(scenario)  # refuses an unknown name or a missing file, listing the shipped ones
    value = scenario if path.parent == SCENARIOS_DIR and path.stem == scenario else str(path)
    env = dataclasses.replace(cfg.env, kwargs={**cfg.env.kwargs, "scenario": value})
    return dataclasses.replace(cfg, env=env)


def _evaluate(args: argparse.Namespace) -> int:
    from pomsrl.carfollowing.defaults import POLICIES_DIR, config_file, policy_folder

    names = list(dict.fromkeys(name for group in args.baseline for name in group))
    if args.run_dir is None:
        if not names:
            from pomsrl.agents.errors import AgentConfigError

            raise AgentConfigError(
                "nothing to evaluate: give a POLICY (a run folder or a shipped policy) or --baseline"
            )
        run_dir = None
    else:
        run_dir = policy_folder(args.run_dir)  # before torch loads (seconds): a mistyped name fails at once
    from pomsrl.agents.config import load_config
    from pomsrl.agents.evaluation import evaluate_policy, summarise
    from pomsrl.agents.gym_setup import make_env
    from pomsrl.agents.plots import plot_trajectories
    from pomsrl.agents.training import load_agent

    if run_dir is None:
        out = args.out or Path(BASELINES_OUT)
        trainer, cfg = None, load_config(config_file("car_following"))
    else:
        out = args.out or (Path("runs") / f"evaluate-{run_dir.name}" if run_dir.parent == POLICIES_DIR else run_dir)
        trainer = load_agent(run_dir, "last" if args.last else "best")
        cfg = trainer.cfg
    if args.scenario is not None:
        cfg = with_scenario(cfg, args.scenario)
    episodes: int | list[int] = args.seeds if args.seeds is not None else args.episodes or cfg.train.eval_episodes
    count = episodes if isinstance(episodes, int) else len(episodes)
    out.mkdir(parents=True, exist_ok=True)
    envs = [make_env(cfg.env) for _ in range(max(1, min(cfg.train.n_envs, count)))]
    run = {"eval_seed": cfg.train.eval_seed, "rho_key": cfg.train.rho_key}
    signals = _signal_reader(envs[0]) if args.clauses else None
    results: dict = {"episodes_evaluated": list(range(count)) if isinstance(episodes, int) else episodes}
    if args.scenario is not None:
        results["scenario"] = cfg.env.kwargs["scenario"]
    series: dict[str, list] = {}
    clauses: dict[str, dict] = {}
    try:
        if trainer is not None:
            policy = f"{cfg.algo} ({'last' if args.last else 'best'} policy)"
            series[policy] = []
            rows = evaluate_policy(
                envs,
                trainer.agent.act,
                history=trainer.history,
                episodes=episodes,
                shield=trainer.shield,
                trajectories=series[policy],
                signals=signals,
                **run,
            )
            summary = summarise(rows)
            results.update(policy="last" if args.last else "best", summary=summary, episodes=rows)
            if trainer.shield is not None:
                honest = evaluate_policy(envs, trainer.agent.act, history=trainer.history, episodes=episodes, **run)
                results["unshielded"] = summarise(honest)
            print(
                f"{policy}: "
                + format_summary(
                    {**summary, **{f"unshielded_{k}": v for k, v in results.get("unshielded", {}).items()}}
                )
            )
            if signals is not None:
                clauses[policy] = _clauses(envs[0], series[policy])
        history = trainer.history if trainer is not None else 1
        returns: dict[str, list[float]] = {}
        if trainer is not None:
            returns["summary"] = [row["return"] for row in results["episodes"]]
        for name in names:
            from pomsrl.carfollowing.baselines import baseline_policy

            label = f"baseline {name}"
            series[label] = []
            baseline = baseline_policy(name, envs[0].unwrapped)
            baseline_rows = evaluate_policy(
                envs, baseline, history=history, episodes=episodes, trajectories=series[label], signals=signals, **run
            )
            results[f"baseline_{name}"] = {**summarise(baseline_rows), **getattr(baseline, "diagnostics", dict)()}
            returns[f"baseline_{name}"] = [row["return"] for row in baseline_rows]
            print(f"{label}: " + format_summary(results[f"baseline_{name}"]))
            if signals is not None:
                clauses[label] = _clauses(envs[0], series[label])
        if "oracle" in names:  # every return as a share of the oracle's on the same episodes
            oracle = sum(returns["baseline_oracle"])
            for key, values in returns.items():
                results[key]["return_pct_oracle"] = 100.0 * sum(values) / oracle if oracle else float("nan")
            print(
                "return as % of the oracle's: "
                + ", ".join(
                    f"{key.removeprefix('baseline_')} {results[key]['return_pct_oracle']:.1f}" for key in returns
                )
            )
        if clauses:
            results["clauses"] = clauses
            for label, record in clauses.items():
                shares = ", ".join(f"{item['clause']}: {item['share']:.3f}" for item in record["clauses"])
                print(f"clauses determining rho, {label} ({record['samples']} samples): {shares}")
        for trajectory in (t for values in series.values() for t in values):
            trajectory.pop("signals", None)
        path = out / "evaluation.json"
        path.write_text(json.dumps(results, indent=2))
        title = f"{cfg.algo} on {cfg.env.id}" if trainer is not None else f"baselines on {cfg.env.id}"
        plot = plot_trajectories(series, out / "evaluation.png", f"{title}: evaluation episodes", _action_axes(envs[0]))
    finally:
        if trainer is not None:
            trainer.close()
        for env in envs:
            env.close()
    print(f"wrote {path} and {plot}")
    return 0


def _signal_reader(env: gym.Env) -> Callable[[gym.Env], tuple[float, ...]]:
    """What the clause attribution needs of each sample: the scenario's named signals, in order."""
    from pomsrl.carfollowing.env import CarFollowingEnv

    if not isinstance(env.unwrapped, CarFollowingEnv):
        from pomsrl.agents.errors import AgentConfigError

        raise AgentConfigError("--clauses reads the named signals of the car-following environment")
    return lambda each: tuple(cast(CarFollowingEnv, each.unwrapped).signals.values())


def _clauses(env: gym.Env, trajectories: list[dict]) -> dict:
    """Clause attribution (:func:`pomsrl.monitor.clauses.clause_attribution`) per episode, pooled by samples."""
    import numpy as np

    from pomsrl.carfollowing.env import CarFollowingEnv
    from pomsrl.monitor.clauses import TIE_RULE, clause_attribution

    unwrapped = cast(CarFollowingEnv, env.unwrapped)
    names = list(unwrapped.scenario.signals)
    total, pooled, tied = 0, None, 0.0
    formula = ""
    for trajectory in trajectories:
        values = trajectory["signals"]
        trace = {name: values[:, index] for index, name in enumerate(names)}
        found = clause_attribution(unwrapped.formula, trace, unwrapped.scenario.dt, unwrapped.derived_signals)
        weights = np.array([found.share, found.attains, found.alone]) * found.samples
        pooled = weights if pooled is None else pooled + weights
        tied += found.tied * found.samples
        total += found.samples
        formula, clause_names = found.formula, found.clauses
    assert pooled is not None
    share, attains, alone = pooled / max(total, 1)
    return {
        "formula": formula,
        "samples": total,
        "tie_rule": TIE_RULE,
        "tied": tied / max(total, 1),
        "clauses": [
            {"clause": c, "share": float(s), "attains": float(a), "alone": float(o)}
            for c, s, a, o in zip(clause_names, share, attains, alone, strict=True)
        ],
    }


def _action_axes(env: gym.Env) -> list[ActionAxis] | None:
    """The case study's actions as the plot draws them: named, in the scenario's units; None
    (normalised values) for an environment that does not name its actions."""
    from pomsrl.agents.plots import ActionAxis
    from pomsrl.carfollowing.env import CarFollowingEnv

    if not isinstance(env.unwrapped, CarFollowingEnv):
        return None
    return [
        ActionAxis(f"{action.name} [{action.unit}]" if action.unit else action.name, action.scale)
        for action in env.unwrapped.actions
    ]
