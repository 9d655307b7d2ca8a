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
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import tomli_w

from pomsrl.agents.algorithms import ALGORITHMS
from pomsrl.agents.checkpoint import CHECKPOINT_NAME
from pomsrl.agents.metrics import training_seconds
from pomsrl.agents.pack import manifest_name, member_folder, pack_of
from pomsrl.app.experiments.errors import ExperimentError
from pomsrl.app.experiments.executors import Executor, LocalExecutor, Task
from pomsrl.app.experiments.provenance import commit
from pomsrl.app.experiments.references import REFERENCE_BASELINES, score_baselines, score_shielded
from pomsrl.carfollowing.defaults import DEFAULT_SCENARIO, config_file, scenario_file
from pomsrl.folder_claim import CLAIM_NAME, claim_folder
from pomsrl.transport.launch import die_with_parent

logger = logging.getLogger(__name__)

DEFAULT_CONFIG = config_file("car_following")
DONE = "done.json"
COMPARING = "pomsrl experiment compare"
"""What a comparison's driver names itself as in its folder's claim (:mod:`pomsrl.folder_claim`)."""


@dataclass(frozen=True)
class CompareConfig:
    """What the comparison runs; written to ``OUT/compare.json``."""

    algos: tuple[str, ...] = tuple(ALGORITHMS)
    """Every algorithm of the table (pomsrl.agents.algorithms) by default, the baseline first."""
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
    scenario: str | None = None
    """Scenario every run trains on (a shipped name or a path); None = the config's."""
    task: str | None = None
    """Task file every run trains on (``pomsrl/Task-v0``, docs/tasks.md); None = the config's env."""
    seeds_per_process: int = 10
    """Seeds of one algorithm trained together in one process, as a pack (:mod:`pomsrl.agents.pack`);
    1 = each run in a process of its own. 10 by measurement (``benchmarks.training_throughput``):
    the most steps per second per core for ddpg (1.62x alone at K = 10, 1.48x at 5), and as many as
    K = 5 for pom-sddpg (1.21x / 1.22x); docs/agents.md, "Packed seeds"."""
    baselines: tuple[str, ...] = REFERENCE_BASELINES
    """Baseline controllers scored on the runs' test episodes after the training
    (:mod:`pomsrl.app.experiments.references`)."""


def run_dir(out: Path, algo: str, seed: int) -> Path:
    return member_folder(out / algo, seed)


def task_name(seeds: list[int]) -> str:
    """``seed-3`` for a run alone, ``seeds-0-1-2`` for a pack: its log's name and its name in progress lines."""
    return f"seed-{seeds[0]}" if len(seeds) == 1 else f"seeds-{'-'.join(map(str, seeds))}"


def prepare_config(cfg: CompareConfig, out: Path) -> Path:
    """The shared config with the episode budget applied, written once into ``out``."""
    from pomsrl.agents.config import TrainConfig
    from pomsrl.cosim.scenario import load_scenario
    from pomsrl.tasks import load_task

    source = Path(cfg.config)
    if not source.is_file():
        raise ExperimentError(f"training config {source} does not exist")
    values = tomllib.loads(source.read_text())
    env = dict(values.get("env", {}))
    if cfg.task is not None:
        if cfg.scenario is not None:
            raise ExperimentError("--task names its own scenario (its [task] scenario); drop --scenario")
        task = load_task(cfg.task)
        env.update(task.env_fields(env.get("kwargs", {})))
        values["env"] = env
        steps_per_episode = task.steps_per_episode()
    else:
        if cfg.scenario is not None:  # a shipped name as given, a path made absolute (the config moves into out)
            path = scenario_file(cfg.scenario)
            given = cfg.scenario if path.stem == cfg.scenario else str(path)
            env["kwargs"] = {**env.get("kwargs", {}), "scenario": given}
            values["env"] = env
        scenario = env.get("kwargs", {}).get("scenario") or DEFAULT_SCENARIO
        steps_per_episode = load_scenario(scenario_file(scenario)).steps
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


def _train_command(config: Path, algo: str, seeds: list[int], algo_dir: Path) -> list[str]:
    """``pomsrl train`` for one task: resume it if it committed a checkpoint, else start it afresh.

    One seed trains alone (``--seed``, into ``algo_dir/seed-N``), several as a pack (``--seeds``,
    the members in the same folders, :mod:`pomsrl.agents.pack`). Decided under the members' claims
    (:func:`~pomsrl.folder_claim.claim_folder`): a retried task's killed predecessor, dying a moment
    after it, is waited for (it may commit a checkpoint on its way out), and one still writing
    them refuses the task instead of having its files deleted under it.
    """
    members = [member_folder(algo_dir, seed) for seed in seeds]
    base = [sys.executable, "-m", "pomsrl", "train"]
    committed = members[0] / CHECKPOINT_NAME if len(seeds) == 1 else algo_dir / manifest_name(seeds)
    with ExitStack() as claims:
        started = [folder for folder in members if folder.exists()]
        for folder in started:
            claims.enter_context(claim_folder(folder, COMPARING))
        if committed.exists():
            return [*base, "--resume", str(members[0]), "--no-progress"]
        for folder in started:
            _clear_unstarted(folder)
    where = ["--seed", str(seeds[0]), "--out", str(members[0])]
    if len(seeds) > 1:
        where = ["--seeds", ",".join(map(str, seeds)), "--out", str(algo_dir)]
    return [*base, "--algo", algo, "--config", str(config), *where, "--no-progress"]


def _clear_unstarted(folder: Path) -> None:
    """Empty a run folder whose training died before its first checkpoint (nothing in it to keep),
    keeping its claim file: removing a file another process may be waiting to lock would split
    the claim in two (:data:`~pomsrl.folder_claim.CLAIM_NAME`)."""
    for path in folder.iterdir():
        if path.name == CLAIM_NAME:
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()


def task_packs(out: Path, algo: str, seeds: list[int], size: int) -> list[list[int]]:
    """The unfinished ``seeds`` of ``algo`` in packs of at most ``size`` (1: each alone).

    A pack started by an earlier call keeps its members, whatever ``size`` is now: its runs can
    only go on together.
    """
    packs: list[list[int]] = []
    alone: list[int] = []
    for seed in seeds:
        started = pack_of(run_dir(out, algo, seed))
        if started is not None:
            if started[1] not in packs:
                packs.append(started[1])
        elif not any(seed in pack for pack in packs):
            alone.append(seed)
    return packs + [alone[i : i + size] for i in range(0, len(alone), size)]


def train_run(config_text: str, algo: str, seeds: list[int], algo_dir: str) -> list[dict[str, Any]]:
    """Train (or resume) the runs of ``seeds`` of ``algo`` into ``algo_dir``; the body of a compare task.

    Runs ``pomsrl train`` as a child process on one torch thread, wherever the executor put
    this task, and returns each run's record and its small result files (:data:`RESULT_FILES`),
    so that the driver gets them also when the nodes share no folder.
    """
    folder = Path(algo_dir)
    folder.mkdir(parents=True, exist_ok=True)
    config = folder.parent / "train_config.toml"
    if not config.exists() or config.read_text() != config_text:
        config.write_text(config_text)
    name = task_name(seeds)
    log_path = folder / f"{name}.log"
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    start = time.perf_counter()
    with log_path.open("a") as log:
        if _STOPPING.is_set():  # taken off the queue as the driver stopped: start nothing
            raise ExperimentError(f"{algo} {name.replace('-', ' ', 1)} not started: the comparison is stopping")
        training = subprocess.Popen(
            _train_command(config, algo, seeds, folder),
            stdout=log,
            stderr=subprocess.STDOUT,
            env=environment,
            preexec_fn=die_with_parent,  # a run killed with its worker must not write on
        )
        with _RUNNING_LOCK:
            _RUNNING.add(training)
            if _STOPPING.is_set():  # started while the driver was stopping the others
                training.send_signal(signal.SIGTERM)
        try:
            returncode = training.wait()
        finally:
            with _RUNNING_LOCK:
                _RUNNING.discard(training)
    wall = time.perf_counter() - start
    if returncode != 0:
        tail = log_path.read_text(errors="replace").strip().splitlines()[-1:] or [""]
        raise ExperimentError(
            f"{algo} {name.replace('-', ' ', 1)} failed (exit {returncode}): {tail[0]}; see {log_path}; "
            "rerun the same command to resume it"
        )
    results = []
    for seed in seeds:
        run = member_folder(folder, seed)
        record = {"algo": algo, "seed": seed, "wall_s": training_seconds(run) or wall, "pack": len(seeds)}
        (run / DONE).write_text(json.dumps(record))
        files = {name: (run / name).read_bytes() for name in RESULT_FILES if (run / name).exists()}
        results.append({"record": record, "files": files})
    return results


_RUNNING: set[subprocess.Popen[bytes]] = set()
"""The training processes this driver's local tasks run now, so an interrupt stops them too."""
_RUNNING_LOCK = threading.Lock()
_STOPPING = threading.Event()
"""Set once the driver stops: a training that a worker thread starts after it is stopped at once."""


def _stop_trainings() -> None:
    """Stop the running trainings: each stops cleanly and keeps its last checkpoint.

    Ctrl-C in a terminal reaches them already (one process group; a training passes on one
    signal only, so this second one changes nothing); a signal to the driver alone (``kill PID``,
    ``kill -INT PID``) would otherwise leave the interpreter waiting, at exit, for runs of many
    minutes. SIGTERM, not SIGINT: what schedulers send, and never ignored by a training (one
    started by a background job ignores SIGINT until its supervisor's handler is up). A second
    signal to the driver while this runs is held back until every training has had its SIGTERM.
    """
    held = {signal.SIGINT, signal.SIGTERM}
    blocked = threading.current_thread() is threading.main_thread()
    if blocked:
        signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        with _RUNNING_LOCK:
            _STOPPING.set()
            for training in _RUNNING:
                if training.poll() is None:
                    training.send_signal(signal.SIGTERM)
    finally:
        if blocked:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, held)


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
    interrupted ones. Failed runs are reported with their logs after the others finished. Refused
    while another process writes ``out`` (:func:`~pomsrl.folder_claim.claim_folder`): two drivers
    of one folder would restart each other's packs."""
    unknown = [a for a in cfg.algos if a not in ALGORITHMS]
    if unknown:
        raise ExperimentError(f"unknown algorithm(s) {', '.join(unknown)}; valid: {', '.join(ALGORITHMS)}")
    if cfg.seeds_per_process < 1:
        raise ExperimentError(f"--seeds-per-process must be at least 1, got {cfg.seeds_per_process}")
    if cfg.episodes < 2:
        raise ExperimentError(f"--episodes must be at least 2, got {cfg.episodes}")
    with claim_folder(out, COMPARING):
        _train_claimed(cfg, out, executor, report)


def _train_claimed(cfg: CompareConfig, out: Path, executor: Executor | None, report: Callable[[str], None]) -> None:
    _STOPPING.clear()  # a caller in Python may compare again after a stopped comparison

    write_compare_record(cfg, out)
    config_text = prepare_config(cfg, out).read_text()
    pending = [(a, s) for a in cfg.algos for s in cfg.seeds if not (run_dir(out, a, s) / DONE).exists()]
    total = len(cfg.algos) * len(cfg.seeds)
    report(f"{total - len(pending)} runs already finished, {len(pending)} to train in {out}")
    executor = executor or LocalExecutor(cfg.jobs or os.cpu_count() or 1)
    tasks = []
    for algo in cfg.algos:
        waiting = [seed for a, seed in pending if a == algo]
        for seeds in task_packs(out, algo, waiting, cfg.seeds_per_process):
            name = task_name(seeds)
            folder = (out / algo).resolve()
            log = str(folder / f"{name}.log")
            tasks.append(Task(f"{algo} {name}", train_run, (config_text, algo, seeds, str(folder)), log))
    failures = []
    try:
        outcomes = executor.run(tasks, report)
    except BaseException:  # Ctrl-C, SIGTERM (the CLI's Terminated), or a failure of the executor itself
        _stop_trainings()
        raise
    for outcome in outcomes:
        if not outcome.ok:
            failures.append(f"{outcome.task.name}: {outcome.error}")
            continue
        for result in outcome.value:
            folder = run_dir(out, result["record"]["algo"], result["record"]["seed"])
            folder.mkdir(parents=True, exist_ok=True)
            for name, data in result["files"].items():
                if not (folder / name).exists() or (folder / name).read_bytes() != data:
                    (folder / name).write_bytes(data)
    if failures:
        raise ExperimentError(f"{len(failures)} run(s) failed:\n" + "\n".join(failures))
    score_baselines(out, cfg.baselines, report)
    if cfg.task is None:  # the shield is car following's (a task names none yet)
        for algo in cfg.algos:
            for seed in cfg.seeds:
                score_shielded(run_dir(out, algo, seed))
