"""``pomsrl demo``: the product's shape in one command.

Starts ``pomsrl monitor serve`` and ``pomsrl cosim serve`` as separate processes on loopback,
runs a few episodes of the car-following environment, or of any task (``task``: a task file,
docs/tasks.md), over Zenoh (the env's third process is this one) with a baseline or trained
policy, writes what happened to the output folder, and stops both services with SIGTERM. Files
written (docs/protocol.md, "Running it"):

- ``config.toml`` — the resolved demo and environment configuration (re-runnable);
- ``episodes.csv`` — one row per episode: seed, steps, return, min robustness, violations, end;
- ``steps.csv`` — one row per step: the action (each entry in [-1, 1], named by the scenario),
  reward, rho and the recorded signals (car following: gaps and speed; a task: all its signals);
- ``summary.json`` — totals, step latency, dropped stale replies, how each service stopped;
- ``logs/monitor.log``, ``logs/cosim.log`` — the services' own logs.

The three processes authenticate with a credentials file made for this demo only
(:mod:`pomsrl.transport.auth`), in a private temporary folder: no other user's process can
connect to them, and no process outside the demo can drive its run. Each session reads the
file when it opens, so the folder is removed as soon as the three are open (and, should this
process die before, by a watcher that waits for it: :func:`pomsrl.transport.launch.remove_when_gone`).
The services die with the demo: they get SIGTERM when this process ends, even by kill -9
(PR_SET_PDEATHSIG, ``with_parent`` of :func:`pomsrl.transport.launch.start`).

Rows are written as episodes finish, so a failure (a service lost mid-run) keeps what was
recorded so far, and the summary names the error.
"""

from __future__ import annotations

import csv
import json
import logging
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, cast

import numpy as np

from pomsrl.agents.episode import outcome
from pomsrl.agents.history import RollingHistory

if TYPE_CHECKING:
    import gymnasium as gym

    from pomsrl.tasks.task import Task

logger = logging.getLogger(__name__)

POLICIES = ("idm", "random", "agent")

CAR_RECORDED = ("d_f", "d_b", "v")
"""The car-following signals a step row of ``steps.csv`` records."""


@dataclass(frozen=True)
class DemoConfig:
    """What ``pomsrl demo`` runs."""

    out: str = "runs/demo"
    episodes: int = 3
    seed: int = 0
    policy: str = "idm"
    """``idm`` (the baseline controller of pomsrl.carfollowing.controllers, car following only),
    ``random`` (uniform actions), or ``agent`` (the deterministic policy of the trained run in ``agent``)."""
    agent: str = ""
    """Run folder written by ``pomsrl train`` (for ``policy = "agent"``)."""
    task: str = ""
    """A task's name or file (docs/tasks.md) to run instead of car following; an agent trained on
    a task runs on it without this."""
    run: str = "demo"
    lifetime_s: float = 120.0
    """Upper bound on the services' life, in case this process dies without stopping them."""
    env: dict[str, Any] = field(default_factory=dict)
    """Extra CarFollowingConfig fields (scenario, spec, eta, ...); car following only."""


@dataclass(frozen=True)
class _Target:
    """What the demo runs: the monitor's and the cosim's command lines, the env over Zenoh, and
    what a row of ``steps.csv`` records; one for car following, one for a task."""

    monitor_arguments: list[str]
    scenario: str
    make_env: Callable[[dict[str, Any]], gym.Env]
    settings: dict[str, Any]
    """The env's resolved settings, for ``config.toml``."""
    recorded: tuple[str, ...]
    """Signals a step row records, after action, reward and rho."""


def _car_target(fields: dict[str, Any]) -> _Target:
    from pomsrl.carfollowing.env import CarFollowingConfig, CarFollowingEnv

    config = CarFollowingConfig(**fields)
    return _Target(
        config.monitor_arguments(),
        str(config.scenario),
        lambda zenoh: CarFollowingEnv(config, zenoh=zenoh),
        _plain(asdict(config)),
        CAR_RECORDED,
    )


def _task_target(task: Task) -> _Target:
    from pomsrl.tasks.env import TaskEnv

    return _Target(
        ["monitor", "serve", "--task", task.env_kwarg],
        str(task.scenario),
        lambda zenoh: TaskEnv(task, zenoh=zenoh),
        {"task": task.env_kwarg},
        tuple(task.load_scenario().signals),
    )


def _target(config: DemoConfig, trained: _Trained | None) -> _Target:
    """The car-following env (with the trained run's settings) or the task the config or the
    trained run names."""
    from pomsrl.tasks.task import load_task
    from pomsrl.transport.errors import TransportError

    trained_task = str(trained.env_kwargs.get("task", "")) if trained else ""
    if not (config.task or trained_task):
        return _car_target({**(trained.env_kwargs if trained else {}), **config.env})
    task = load_task(config.task or trained_task)
    if config.task and trained_task and task.path != load_task(trained_task).path:
        raise TransportError(
            f"--task {config.task} but the agent was trained on the task {trained_task}: "
            "drop --task (an agent runs on what it was trained on)"
        )
    if config.env:
        raise TransportError(f"a task demo takes its scenario from the task file; {sorted(config.env)} do not apply")
    if config.policy == "idm":
        raise TransportError(
            "the idm policy drives the car-following ego; a task demo takes --policy random or --agent RUN_DIR"
        )
    return _task_target(task)


def run_demo(config: DemoConfig) -> dict[str, Any]:
    """Run the demo (see the module docstring) and return its summary."""
    import tomli_w

    from pomsrl.carfollowing.defaults import policy_folder
    from pomsrl.tasks.remote import RemoteBackend
    from pomsrl.transport import auth, launch
    from pomsrl.transport.errors import TransportError

    if config.policy not in POLICIES:
        raise TransportError(f"unknown demo policy {config.policy!r}; choose one of {', '.join(POLICIES)}")
    if (config.policy == "agent") != bool(config.agent):
        raise TransportError("the agent policy needs --agent RUN_DIR (a folder written by pomsrl train), and only it")
    trained = _load_trained(policy_folder(config.agent)) if config.agent else None
    target = _target(config, trained)
    out = Path(config.out)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    private = Path(tempfile.mkdtemp(prefix="pomsrl-demo-"))  # 0700: this user's processes only
    cleaner = launch.remove_when_gone(private)  # even when this process is killed
    credentials = str(auth.create(private / "zenoh-users.txt"))
    lifetime = ["--lifetime", str(config.lifetime_s), "--credentials", credentials]
    started = time.monotonic()
    services: list[launch.ServiceProcess] = []
    summary: dict[str, Any] = {"episodes": [], "error": None}
    try:
        services.append(
            launch.start(
                "monitor", target.monitor_arguments + lifetime, f"tcp/127.0.0.1:{launch.free_port()}", with_parent=True
            )
        )
        services.append(
            launch.start(
                "cosim",
                ["cosim", "serve", target.scenario, "--run", config.run, "--connect", services[0].endpoint, *lifetime],
                f"tcp/127.0.0.1:{launch.free_port()}",
                with_parent=True,
            )
        )
        summary["startup_s"] = time.monotonic() - started
        zenoh = {"run": config.run, "connect": [s.endpoint for s in services], "credentials": credentials}
        env = target.make_env(zenoh)
        shutil.rmtree(private, ignore_errors=True)  # every session has read it: no secret stays on disk
        resolved = {"demo": {k: v for k, v in asdict(config).items() if k != "env"}, "env": target.settings}
        (out / "config.toml").write_text(tomli_w.dumps(_plain(resolved)))
        policy = _policy(config, env, trained)
        try:
            with (
                open(out / "episodes.csv", "w", newline="") as episodes_file,
                open(out / "steps.csv", "w", newline="") as steps_file,
            ):
                episodes = csv.writer(episodes_file)
                steps = csv.writer(steps_file)
                episodes.writerow(["episode", "seed", "steps", "return", "min_rho", "violation_steps", "ended_by"])
                actions = list(cast("Any", env.unwrapped).backend.action_names)
                steps.writerow(["episode", "step", "t", *actions, "reward", "rho", *target.recorded])
                step_times: list[float] = []
                for episode in range(config.episodes):
                    seed = config.seed + episode
                    row = _episode(env, episode, seed, policy, target.recorded, steps, step_times)
                    episodes.writerow(row)
                    episodes_file.flush()
                    steps_file.flush()
                    summary["episodes"].append(
                        dict(zip(["episode", "seed", "steps", "return", "min_rho", "violation_steps", "ended_by"], row))
                    )
                times = np.array(step_times) * 1e6
                summary["step_us"] = {"p50": float(np.percentile(times, 50)), "p99": float(np.percentile(times, 99))}
                backend = cast("Any", env.unwrapped).backend
                summary["stale_replies_dropped"] = backend.stale if isinstance(backend, RemoteBackend) else 0
        finally:
            env.close()
    except Exception as error:
        summary["error"] = f"{type(error).__name__}: {error}"
        raise
    finally:
        summary["services"] = {}
        for service in reversed(services):
            code = launch.stop(service)
            summary["services"][service.name] = {"exit_code": code, "stop_s": service.stop_seconds}
            shutil.copy(service.log_path, out / "logs" / f"{service.name}.log")
        shutil.rmtree(private, ignore_errors=True)
        launch.stop_cleaner(cleaner)
        summary["wall_s"] = time.monotonic() - started
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


@dataclass
class _Trained:
    """A trained run's deterministic policy and the env settings it was trained with."""

    act: Any
    history: int
    env_kwargs: dict[str, Any]
    shield: Any
    """The run's safety shield (``[train] shield``), applied in the demo as in evaluation; or None."""


def _load_trained(run_dir: Path) -> _Trained:
    from pomsrl.agents.training import load_agent

    trainer = load_agent(run_dir)  # the best policy; only the networks are needed: the demo's env runs over Zenoh
    trainer.close()
    return _Trained(trainer.agent.act, trainer.history, dict(trainer.cfg.env.kwargs), trainer.shield)


class _RowWriter(Protocol):
    """The part of a :func:`csv.writer` that :func:`_episode` uses."""

    def writerow(self, row: Iterable[Any], /) -> Any: ...


@dataclass
class _DemoPolicy:
    """A policy over stacked observations (:data:`pomsrl.agents.evaluation.Policy`) and its history."""

    act: Callable[[np.ndarray], np.ndarray]
    history: RollingHistory
    shield: Any = None

    def __call__(self, observation: np.ndarray, first: bool) -> np.ndarray:
        if first:
            self.history.reset(0, observation)
        else:
            self.history.push(observation[None])
        stacked = self.history.stacked()
        action = np.clip(self.act(stacked)[0], -1.0, 1.0).astype(np.float32)
        return action if self.shield is None else self.shield(stacked[0], action)


def _policy(config: DemoConfig, env: gym.Env, trained: _Trained | None) -> _DemoPolicy:
    """The configured policy: the trained agent, the IDM baseline, or uniform random actions."""
    from pomsrl.agents.evaluation import EpisodePolicy
    from pomsrl.carfollowing.baselines import baseline_policy
    from pomsrl.carfollowing.env import CarFollowingEnv

    shape = env.observation_space.shape or (0,)
    if trained is not None:
        return _DemoPolicy(trained.act, RollingHistory(shape, trained.history), trained.shield)
    if config.policy == "random":
        rng = np.random.default_rng(config.seed)
        width = (env.action_space.shape or (1,))[0]
        return _DemoPolicy(lambda obs: rng.uniform(-1.0, 1.0, (len(obs), width)), RollingHistory(shape, 1))
    idm = baseline_policy("idm", cast("CarFollowingEnv", env))
    if isinstance(idm, EpisodePolicy):  # only the optimising baselines are; IDM is a plain policy
        raise TypeError("the IDM baseline is expected to be a plain policy over observations")
    return _DemoPolicy(idm, RollingHistory(shape, 1))


def _episode(
    env: gym.Env,
    episode: int,
    seed: int,
    policy: _DemoPolicy,
    recorded: tuple[str, ...],
    steps: _RowWriter,
    step_times: list[float],
) -> list[Any]:
    """One episode; appends its steps to the CSV writer; returns the episode row."""
    observation, info = env.reset(seed=seed)
    total, rhos, ended_by, k = 0.0, [info["rho"]], "time_limit", 0
    while True:
        action = policy(observation, k == 0)
        started = time.perf_counter()
        observation, reward, terminated, truncated, info = env.step(action)
        step_times.append(time.perf_counter() - started)
        k += 1
        total += float(reward)
        rhos.append(info["rho"])
        signals = cast("Any", env.unwrapped).signals
        steps.writerow(
            [episode, k, info.get("t"), *action.tolist(), reward, info["rho"], *(signals[name] for name in recorded)]
        )
        if terminated or truncated:
            ended_by = outcome(info, terminated, truncated) or "time_limit"
            break
    rho = np.array(rhos)
    return [episode, seed, k, total, float(np.nanmin(rho)), int(np.sum(rho < 0)), ended_by]


def _plain(value: Any) -> Any:
    """A TOML-writable copy (mappings and lists, no None)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value
