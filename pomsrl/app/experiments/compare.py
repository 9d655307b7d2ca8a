"""The algorithm comparison (the paper's Fig. 8): every algorithm over the same seeds.

Each (algorithm, seed) is one ``pomsrl train`` run in its own process and run folder
(``OUT/<algo>/seed-<n>/``), each with one torch thread, run by an executor
(:mod:`pomsrl.app.experiments.executors`: this machine's cores, or a Ray cluster). The
comparison is resumable: a finished run (``done.json``) is skipped, an interrupted one
continues from its last checkpoint (``pomsrl train --resume``), and the aggregation
(:mod:`pomsrl.app.experiments.aggregate`) reads only the run folders, so it can be redone alone.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import tomllib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import tomli_w

from pomsrl.agents.metrics import training_seconds
from pomsrl.app.experiments.errors import ExperimentError
from pomsrl.app.experiments.executors import Executor, LocalExecutor, Task
from pomsrl.app.experiments.provenance import commit
from pomsrl.carfollowing.defaults import DEFAULT_SCENARIO, config_file
from pomsrl.transport.launch import die_with_parent

logger = logging.getLogger(__name__)

DEFAULT_CONFIG = config_file("car_following")
ALGORITHMS = ("ddpg", "rrs-sddpg", "rper-sddpg", "pom-sddpg")
DONE = "done.json"


@dataclass(frozen=True)
class CompareConfig:
    """What the comparison runs; written to ``OUT/compare.json``."""

    algos: tuple[str, ...] = ALGORITHMS
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    episodes: int = 60
    """Training budget in full-length episodes (``train.total_steps`` = episodes x episode length,
    ``train.n_envs`` at most episodes)."""
    config: str = str(DEFAULT_CONFIG)
    """Shared training config; each algorithm adds its own defaults on top."""
    jobs: int = 0
    """Runs in parallel on the local executor; 0 = the number of CPU cores."""
    executor: str = "local"
    """Where the runs executed: "local" or "ray" (recorded in compare.json and the report)."""


def run_dir(out: Path, algo: str, seed: int) -> Path:
    return out / algo / f"seed-{seed}"


def prepare_config(cfg: CompareConfig, out: Path) -> Path:
    """The shared config with the episode budget applied, written once into ``out``."""
    from pomsrl.agents.config import TrainConfig
    from pomsrl.cosim.scenario import load_scenario

    source = Path(cfg.config)
    if not source.is_file():
        raise ExperimentError(f"training config {source} does not exist")
    values = tomllib.loads(source.read_text())
    scenario = values.get("env", {}).get("kwargs", {}).get("scenario") or DEFAULT_SCENARIO
    steps_per_episode = load_scenario(scenario).steps
    train = dict(values.get("train", {}))
    train["total_steps"] = cfg.episodes * steps_per_episode
    learning_starts = int(train.get("learning_starts", TrainConfig().learning_starts))
    train["learning_starts"] = min(learning_starts, train["total_steps"] // 4)
    # The environments share the budget: with more of them than episodes each would stop
    # mid-episode and no training episode would end, leaving the aggregation nothing to read.
    train["n_envs"] = min(int(train.get("n_envs", TrainConfig().n_envs)), cfg.episodes)
    train["progress"] = False
    values["train"] = train
    path = out / "train_config.toml"
    path.write_text(tomli_w.dumps(values))
    return path


RESULT_FILES = ("config.toml", "metrics.jsonl", "train.csv", "eval.csv", "test.csv", DONE)
"""What a finished run sends back to the driver: everything the aggregation reads (a few hundred kB)."""


def _train_command(config: Path, algo: str, seed: int, folder: Path) -> list[str]:
    if (folder / "checkpoint.pt").exists():
        return [sys.executable, "-m", "pomsrl", "train", "--resume", str(folder), "--no-progress"]
    if folder.exists():  # started but died before its first checkpoint: nothing to keep
        shutil.rmtree(folder)
    return [
        sys.executable,
        "-m",
        "pomsrl",
        "train",
        "--algo",
        algo,
        "--config",
        str(config),
        "--seed",
        str(seed),
        "--out",
        str(folder),
        "--no-progress",
    ]


def train_run(config_text: str, algo: str, seed: int, folder: str) -> dict[str, Any]:
    """Train (or resume) one (algo, seed) run into ``folder``; the body of a compare task.

    Runs ``pomsrl train`` as a child process on one torch thread, wherever the executor put
    this task, and returns the run's record and its small result files (:data:`RESULT_FILES`),
    so that the driver gets them also when the nodes share no folder.
    """
    run = Path(folder)
    run.parent.mkdir(parents=True, exist_ok=True)
    config = run.parent.parent / "train_config.toml"
    if not config.exists() or config.read_text() != config_text:
        config.write_text(config_text)
    log_path = run.parent / f"seed-{seed}.log"
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    start = time.perf_counter()
    with log_path.open("a") as log:
        training = subprocess.Popen(
            _train_command(config, algo, seed, run),
            stdout=log,
            stderr=subprocess.STDOUT,
            env=environment,
            preexec_fn=die_with_parent,  # a run killed with its worker must not write on
        )
        with _RUNNING_LOCK:
            _RUNNING.add(training)
        try:
            returncode = training.wait()
        finally:
            with _RUNNING_LOCK:
                _RUNNING.discard(training)
    wall = time.perf_counter() - start
    if returncode != 0:
        tail = log_path.read_text(errors="replace").strip().splitlines()[-1:] or [""]
        raise ExperimentError(
            f"{algo} seed {seed} failed (exit {returncode}): {tail[0]}; see {log_path}; "
            "rerun the same command to resume it"
        )
    record = {"algo": algo, "seed": seed, "wall_s": training_seconds(run) or wall}
    (run / DONE).write_text(json.dumps(record))
    files = {name: (run / name).read_bytes() for name in RESULT_FILES if (run / name).exists()}
    return {"record": record, "files": files}


_RUNNING: set[subprocess.Popen[bytes]] = set()
"""The training processes this driver's local tasks run now, so an interrupt stops them too."""
_RUNNING_LOCK = threading.Lock()


def _interrupt_trainings() -> None:
    """Pass an interrupt on to the running trainings: each stops and keeps its last checkpoint.

    Ctrl-C in a terminal reaches them already (one process group); ``kill -INT`` of the driver
    alone would otherwise leave the interpreter waiting, at exit, for runs of many minutes.
    """
    with _RUNNING_LOCK:
        for training in _RUNNING:
            if training.poll() is None:
                training.send_signal(signal.SIGINT)


def write_compare_record(cfg: CompareConfig, out: Path) -> None:
    """Write ``OUT/compare.json``: the configuration and the commit now, plus every commit an earlier
    call on this folder ran at (a resumed sweep may mix code versions; the report says so)."""
    record_path = out / "compare.json"
    earlier = json.loads(record_path.read_text()).get("commits", []) if record_path.exists() else []
    commits = [*earlier, commit()] if commit() not in earlier else earlier
    record_path.write_text(json.dumps({**asdict(cfg), "commit": commit(), "commits": commits}, indent=2))


def run_comparison(
    cfg: CompareConfig, out: Path, executor: Executor | None = None, report: Callable[[str], None] = print
) -> None:
    """Train every missing (algo, seed) run on ``executor`` (default: local processes); resumes
    interrupted ones. Failed runs are reported with their logs after the others finished."""
    from pomsrl.agents.config import ALGORITHMS as KNOWN

    unknown = [a for a in cfg.algos if a not in KNOWN]
    if unknown:
        raise ExperimentError(f"unknown algorithm(s) {', '.join(unknown)}; valid: {', '.join(KNOWN)}")
    if cfg.episodes < 2:
        raise ExperimentError(f"--episodes must be at least 2, got {cfg.episodes}")
    out.mkdir(parents=True, exist_ok=True)

    write_compare_record(cfg, out)
    config_text = prepare_config(cfg, out).read_text()
    pending = [(a, s) for a in cfg.algos for s in cfg.seeds if not (run_dir(out, a, s) / DONE).exists()]
    total = len(cfg.algos) * len(cfg.seeds)
    report(f"{total - len(pending)} runs already finished, {len(pending)} to train in {out}")
    executor = executor or LocalExecutor(cfg.jobs or os.cpu_count() or 1)
    tasks = [
        Task(
            f"{algo} seed {seed}",
            train_run,
            (config_text, algo, seed, str(run_dir(out, algo, seed).resolve())),
            str(run_dir(out, algo, seed).parent / f"seed-{seed}.log"),
        )
        for algo, seed in pending
    ]
    failures = []
    try:
        outcomes = executor.run(tasks, report)
    except KeyboardInterrupt:
        _interrupt_trainings()
        raise
    for outcome in outcomes:
        if not outcome.ok:
            failures.append(f"{outcome.task.name}: {outcome.error}")
            continue
        algo, seed = outcome.value["record"]["algo"], outcome.value["record"]["seed"]
        folder = run_dir(out, algo, seed)
        folder.mkdir(parents=True, exist_ok=True)
        for name, data in outcome.value["files"].items():
            if not (folder / name).exists() or (folder / name).read_bytes() != data:
                (folder / name).write_bytes(data)
    if failures:
        raise ExperimentError(f"{len(failures)} run(s) failed:\n" + "\n".join(failures))
