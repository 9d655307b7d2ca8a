"""``pomsrl demo``: the product's shape in one command.

Starts ``pomsrl monitor serve`` and ``pomsrl cosim serve`` as separate processes on loopback,
runs a few episodes of the car-following environment over Zenoh (the env's third process is
this one) with a baseline policy, writes what happened to the output folder, and stops both
services with SIGTERM. Files written (docs/protocol.md, "The demo"):

- ``config.toml`` — the resolved demo and environment configuration (re-runnable);
- ``episodes.csv`` — one row per episode: seed, steps, return, min robustness, violations, end;
- ``steps.csv`` — one row per step: action, reward, rho, gaps and speeds;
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
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from pomsrl.agents.episode import outcome
from pomsrl.agents.history import RollingHistory

if TYPE_CHECKING:
    from pomsrl.carfollowing.env import CarFollowingEnv

logger = logging.getLogger(__name__)

POLICIES = ("idm", "random", "agent")


@dataclass(frozen=True)
class DemoConfig:
    """What ``pomsrl demo`` runs."""

    out: str = "runs/demo"
    episodes: int = 3
    seed: int = 0
    policy: str = "idm"
    """``idm`` (the baseline controller of pomsrl.carfollowing.controllers), ``random`` (uniform actions), or
    ``agent`` (the deterministic policy of the trained run in ``agent``)."""
    agent: str = ""
    """Run folder written by ``pomsrl train`` (for ``policy = "agent"``)."""
    run: str = "demo"
    lifetime_s: float = 120.0
    """Upper bound on the services' life, in case this process dies without stopping them."""
    env: dict[str, Any] = field(default_factory=dict)
    """Extra CarFollowingConfig fields (scenario, spec, eta, ...)."""


def run_demo(config: DemoConfig) -> dict[str, Any]:
    """Run the demo (see the module docstring) and return its summary."""
    import tomli_w

    from pomsrl.carfollowing.defaults import policy_folder
    from pomsrl.carfollowing.env import CarFollowingConfig, CarFollowingEnv
    from pomsrl.tasks.remote import RemoteBackend
    from pomsrl.transport import auth, launch
    from pomsrl.transport.errors import TransportError

    if config.policy not in POLICIES:
        raise TransportError(f"unknown demo policy {config.policy!r}; choose one of {', '.join(POLICIES)}")
    if (config.policy == "agent") != bool(config.agent):
        raise TransportError("the agent policy needs --agent RUN_DIR (a folder written by pomsrl train), and only it")
    out = Path(config.out)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    trained = _load_trained(policy_folder(config.agent)) if config.agent else None
    env_config = CarFollowingConfig(**{**(trained.env_kwargs if trained else {}), **config.env})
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
                "monitor",
                env_config.monitor_arguments() + lifetime,
                f"tcp/127.0.0.1:{launch.free_port()}",
                with_parent=True,
            )
        )
        services.append(
            launch.start(
                "cosim",
                [
                    "cosim",
                    "serve",
                    env_config.scenario,
                    "--run",
                    config.run,
                    "--connect",
                    services[0].endpoint,
                    *lifetime,
                ],
                f"tcp/127.0.0.1:{launch.free_port()}",
                with_parent=True,
            )
        )
        summary["startup_s"] = time.monotonic() - started
        zenoh = {"run": config.run, "connect": [s.endpoint for s in services], "credentials": credentials}
        env = CarFollowingEnv(env_config, zenoh=zenoh)
        shutil.rmtree(private, ignore_errors=True)  # every session has read it: no secret stays on disk
        resolved = {"demo": {k: v for k, v in asdict(config).items() if k != "env"}, "env": _plain(asdict(env.config))}
        (out / "config.toml").write_text(tomli_w.dumps(resolved))
        policy = _policy(config, env, trained)
        try:
            with (
                open(out / "episodes.csv", "w", newline="") as episodes_file,
                open(out / "steps.csv", "w", newline="") as steps_file,
            ):
                episodes = csv.writer(episodes_file)
                steps = csv.writer(steps_file)
                episodes.writerow(["episode", "seed", "steps", "return", "min_rho", "violation_steps", "ended_by"])
                steps.writerow(["episode", "step", "t", "acceleration", "steering", "reward", "rho", "d_f", "d_b", "v"])
                step_times: list[float] = []
                for episode in range(config.episodes):
                    seed = config.seed + episode
                    row = _episode(env, episode, seed, policy, steps, step_times)
                    episodes.writerow(row)
                    episodes_file.flush()
                    steps_file.flush()
                    summary["episodes"].append(
                        dict(zip(["episode", "seed", "steps", "return", "min_rho", "violation_steps", "ended_by"], row))
                    )
                times = np.array(step_times) * 1e6
                summary["step_us"] = {"p50": float(np.percentile(times, 50)), "p99": float(np.percentile(times, 99))}
                summary["stale_replies_dropped"] = env.backend.stale if isinstance(env.backend, RemoteBackend) else 0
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


def _policy(config: DemoConfig, env: CarFollowingEnv, trained: _Trained | None) -> _DemoPolicy:
    """The configured policy: the trained agent, the IDM baseline, or uniform random actions."""
    from pomsrl.agents.evaluation import EpisodePolicy
    from pomsrl.carfollowing.baselines import baseline_policy

    shape = env.observation_space.shape or (0,)
    if trained is not None:
        return _DemoPolicy(trained.act, RollingHistory(shape, trained.history), trained.shield)
    if config.policy == "random":
        rng = np.random.default_rng(config.seed)
        return _DemoPolicy(
            lambda obs: rng.uniform(-1.0, 1.0, (len(obs), len(env.backend.action_names))), RollingHistory(shape, 1)
        )
    idm = baseline_policy("idm", env)
    if isinstance(idm, EpisodePolicy):  # only the optimising baselines are; IDM is a plain policy
        raise TypeError("the IDM baseline is expected to be a plain policy over observations")
    return _DemoPolicy(idm, RollingHistory(shape, 1))


def _episode(
    env: CarFollowingEnv, episode: int, seed: int, policy: _DemoPolicy, steps: _RowWriter, step_times: list[float]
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
        total += reward
        rhos.append(info["rho"])
        signals = env.signals
        steps.writerow(
            [episode, k, info["t"], *action.tolist(), reward, info["rho"], signals["d_f"], signals["d_b"], signals["v"]]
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
