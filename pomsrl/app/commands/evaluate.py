"""``pomsrl evaluate``: a trained policy and the baseline controllers on the held-out episodes.

Every policy and baseline of one invocation runs the same episodes (episode j resets with
``eval_episode_seed(eval_seed, j)``), so their returns, safety outcomes and clause shares
compare episode for episode; with the oracle among them, each return is also a share of what
the oracle reached on those episodes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from pomsrl.app.commands.train import format_summary, seed_list, with_scenario
from pomsrl.app.numbers import positive_int
from pomsrl.app.streams import Report
from pomsrl.carfollowing.controllers import BASELINES

if TYPE_CHECKING:
    from collections.abc import Callable

    import gymnasium as gym

    from pomsrl.agents.config import RunConfig
    from pomsrl.agents.plots import ActionAxis
    from pomsrl.carfollowing.env import CarFollowingEnv
    from pomsrl.tasks.env import TaskEnv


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


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``pomsrl evaluate`` to the top-level parser."""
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
        "--task",
        default=None,
        metavar="NAME_OR_PATH",
        help="evaluate on this task's environment (docs/tasks.md) instead of the run's; its observation "
        "must be the one the policy was trained on",
    )
    evaluate.add_argument(
        "--spec",
        default=None,
        metavar="NAME_OR_FORMULA",
        help="monitor this safety spec instead of the run's (a named spec or a pSTL formula): rho, the "
        "violations and --clauses change, the policy and the rewards do not (recorded as spec in evaluation.json)",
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
    evaluate.add_argument(
        "--episodes", type=positive_int, default=None, help="episodes (default: the config's eval_episodes)"
    )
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


def _evaluate(args: argparse.Namespace) -> int:
    from pomsrl.carfollowing.defaults import POLICIES_DIR, config_file, policy_folder

    say = Report(sys.stdout)  # a reader that leaves early (| head) must not cost evaluation.json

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
    if args.spec is not None:
        from pomsrl.carfollowing.defaults import resolve_spec

        resolve_spec(args.spec)  # likewise a malformed formula (its caret message)
    from pomsrl.agents.config import load_config
    from pomsrl.agents.evaluation import evaluate_policy, summarise
    from pomsrl.agents.gym_setup import make_env
    from pomsrl.agents.plots import plot_trajectories

    if run_dir is None:  # baselines alone: torch never loads
        cfg = _evaluated_config(load_config(config_file("car_following")), args)  # refusals first
        out = args.out or Path(BASELINES_OUT)
        trainer, which = None, ""
    else:
        from pomsrl.agents.checkpoint import BEST_NAME
        from pomsrl.agents.training import load_agent, load_run_config

        cfg = _evaluated_config(load_run_config(run_dir), args)  # every refusal before an environment starts
        out = args.out or (Path("runs") / f"evaluate-{run_dir.name}" if run_dir.parent == POLICIES_DIR else run_dir)
        which = "last" if args.last or not (run_dir / BEST_NAME).exists() else "best"
        if which == "last" and not args.last:
            say(f"{run_dir} has no {BEST_NAME} (it stopped before its first validation): scoring its last checkpoint")
        trainer = load_agent(run_dir, which)
    episodes: int | list[int] = args.seeds if args.seeds is not None else args.episodes or cfg.train.eval_episodes
    count = episodes if isinstance(episodes, int) else len(episodes)
    out.mkdir(parents=True, exist_ok=True)
    envs = [make_env(cfg.env) for _ in range(max(1, min(cfg.train.n_envs, count)))]
    if trainer is not None and args.task is not None:
        _check_fits(trainer, envs, args.task)
    run: dict[str, Any] = {"eval_seed": cfg.train.eval_seed, "rho_key": cfg.train.rho_key}
    signals = _signal_reader(envs[0]) if args.clauses else None
    results: dict = {"episodes_evaluated": list(range(count)) if isinstance(episodes, int) else episodes}
    for key in ("scenario", "task", "spec"):
        if getattr(args, key) is not None:
            results[key] = cfg.env.kwargs[key]
    series: dict[str, list] = {}
    clauses: dict[str, dict] = {}
    try:
        if trainer is not None:
            policy = f"{cfg.algo} ({which} policy)"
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
            results.update(policy=which, summary=summary, episodes=rows)
            if trainer.shield is not None:
                honest = evaluate_policy(envs, trainer.agent.act, history=trainer.history, episodes=episodes, **run)
                results["unshielded"] = summarise(honest)
            say(
                f"{policy}: "
                + format_summary(
                    {**summary, **{f"unshielded_{k}": v for k, v in results.get("unshielded", {}).items()}}
                )
            )
            if signals is not None:
                clauses[policy] = _clauses(envs[0], series[policy])
        returns: dict[str, list[float]] = {}
        if trainer is not None:
            returns["summary"] = [row["return"] for row in results["episodes"]]
        for name in names:
            from pomsrl.carfollowing.baselines import score_baseline

            label = f"baseline {name}"
            series[label] = []
            baseline_rows, results[f"baseline_{name}"] = score_baseline(
                name, envs, episodes, trajectories=series[label], signals=signals, **run
            )
            returns[f"baseline_{name}"] = [row["return"] for row in baseline_rows]
            say(f"{label}: " + format_summary(results[f"baseline_{name}"]))
            if signals is not None:
                clauses[label] = _clauses(envs[0], series[label])
        if "oracle" in names:  # every return as a share of the oracle's on the same episodes
            oracle = sum(returns["baseline_oracle"])
            for key, values in returns.items():
                results[key]["return_pct_oracle"] = 100.0 * sum(values) / oracle if oracle else float("nan")
            say(
                "return as % of the oracle's: "
                + ", ".join(
                    f"{key.removeprefix('baseline_')} {results[key]['return_pct_oracle']:.1f}" for key in returns
                )
            )
        if clauses:
            from pomsrl.monitor.clauses import ViolationWarnings

            results["clauses"] = clauses
            for label, record in clauses.items():
                shares = ", ".join(f"{item['clause']}: {item['share']:.3f}" for item in record["clauses"])
                say(f"clauses determining rho, {label} ({record['samples']} samples): {shares}")
                say(f"  before violations: {ViolationWarnings.from_dict(record['before_violations']).describe()}")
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
    say(f"wrote {path} and {plot}")
    return say.status(0)


def _check_fits(trainer: Any, envs: list[gym.Env], task: str) -> None:
    """The run's policy reads the task's observation and writes its action, or an error says not
    (after closing what is open)."""
    import numpy as np

    from pomsrl.agents.errors import AgentConfigError

    state = int(np.prod(envs[0].observation_space.shape or (0,)))
    action = int(np.prod(envs[0].action_space.shape or (0,)))
    if trainer.history * state != trainer.obs_dim or action != trainer.action_dim:
        for each in (*envs, trainer):
            each.close()
        raise AgentConfigError(
            f"the task {task} observes {state} values and takes {action} actions; the policy was trained on "
            f"{trainer.obs_dim // trainer.history} and {trainer.action_dim}: evaluate it on its own environment"
        )


def _on_task(cfg: RunConfig, task: str) -> RunConfig:
    """``cfg`` with the task's environment in place of its own (none of the run's env settings apply to it)."""
    import dataclasses

    from pomsrl.tasks import load_task

    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, **load_task(task).env_fields({})))


def _evaluated_config(cfg: RunConfig, args: argparse.Namespace) -> RunConfig:
    """``cfg`` (the run's, or the default's for the baselines alone) on the environment the command
    line asks for: another scenario, a task, another spec."""
    if args.scenario is not None and args.task is not None:
        from pomsrl.agents.errors import AgentConfigError

        raise AgentConfigError("--task names its own scenario (its [task] scenario); drop --scenario")
    if args.scenario is not None:
        cfg = with_scenario(cfg, args.scenario)
    if args.task is not None:
        cfg = _on_task(cfg, args.task)
    if args.spec is not None:
        cfg = _monitoring(cfg, args.spec)
    return cfg


def _monitoring(cfg: RunConfig, spec: str) -> RunConfig:
    """``cfg`` with its car-following environment monitoring ``spec``. The policy's h-history keeps
    the length it was trained with: only rho depends on the spec."""
    import dataclasses

    from pomsrl.agents.errors import AgentConfigError
    from pomsrl.carfollowing import ENV_ID

    if cfg.env.id.rpartition(":")[2] != ENV_ID:
        where = (
            f"the task {cfg.env.kwargs['task']}, which names its own spec in its [spec] table: edit that "
            "(docs/tasks.md)"
            if "task" in cfg.env.kwargs
            else f"{cfg.env.id}, which has no monitor of pomsrl's"
        )
        raise AgentConfigError(
            f"--spec applies to the car-following environment {ENV_ID}; this evaluation runs on {where}"
        )
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, kwargs={**cfg.env.kwargs, "spec": spec}))


def _monitored(env: gym.Env) -> CarFollowingEnv | TaskEnv | None:
    """The environment under the wrappers if it co-simulates a scenario under a monitor, else None."""
    from pomsrl.carfollowing.env import CarFollowingEnv
    from pomsrl.tasks.env import TaskEnv

    return env.unwrapped if isinstance(env.unwrapped, CarFollowingEnv | TaskEnv) else None


def _signal_reader(env: gym.Env) -> Callable[[gym.Env], tuple[float, ...]]:
    """What the clause attribution needs of each sample: the scenario's named signals, in order."""
    if _monitored(env) is None:
        from pomsrl.agents.errors import AgentConfigError

        raise AgentConfigError(
            "--clauses reads the named signals of a monitored scenario (pomsrl/CarFollowing-v0, pomsrl/Task-v0)"
        )
    return lambda each: tuple(cast("CarFollowingEnv | TaskEnv", _monitored(each)).signals.values())


def _clauses(env: gym.Env, trajectories: list[dict]) -> dict:
    """Clause attribution and violation warnings over the episodes (:mod:`pomsrl.monitor.clauses`),
    each episode a trace of its own (the temporal operators do not run across episodes)."""
    from pomsrl.monitor.clauses import ViolationWarnings, clause_attribution, pooled, violation_warnings

    unwrapped = cast("CarFollowingEnv | TaskEnv", _monitored(env))
    names = list(unwrapped.scenario.signals)
    dt, derived = unwrapped.scenario.dt, unwrapped.derived_signals
    traces = [{name: t["signals"][:, i] for i, name in enumerate(names)} for t in trajectories]
    attribution = pooled([clause_attribution(unwrapped.formula, trace, dt, derived) for trace in traces])
    warnings = sum(
        (violation_warnings(unwrapped.formula, trace, dt, derived) for trace in traces), ViolationWarnings(2.0)
    )
    return {**attribution.to_dict(), "before_violations": warnings.to_dict()}


def _action_axes(env: gym.Env) -> list[ActionAxis] | None:
    """The case study's actions as the plot draws them: named, in the scenario's units; None
    (normalised values) for an environment that does not name its actions."""
    from pomsrl.agents.plots import ActionAxis

    monitored = _monitored(env)
    if monitored is None:
        return None
    return [
        ActionAxis(f"{action.name} [{action.unit}]" if action.unit else action.name, action.scale)
        for action in monitored.actions
    ]
