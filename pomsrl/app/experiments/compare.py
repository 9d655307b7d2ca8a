"""The algorithm comparison (the paper's Fig. 8): every algorithm over the same seeds.

Each (algorithm, seed) is one ``pomsrl train`` run in its own process and run folder
(``OUT/<algo>/seed-<n>/``), at most ``jobs`` at a time, each with one torch thread. The
comparison is resumable: a finished run (``done.json``) is skipped, an interrupted one
continues from its last checkpoint (``pomsrl train --resume``), and the aggregation
(:mod:`pomsrl.experiments.aggregate`) reads only the run folders, so it can be redone alone.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

import tomli_w

from pomsrl.app.experiments.errors import ExperimentError
from pomsrl.app.experiments.provenance import commit
from pomsrl.carfollowing.defaults import DEFAULT_SCENARIO, config_file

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
    """Training budget in full-length episodes (``train.total_steps`` = episodes x episode length)."""
    config: str = str(DEFAULT_CONFIG)
    """Shared training config; each algorithm adds its own defaults on top."""
    jobs: int = 0
    """Runs in parallel; 0 = the number of CPU cores."""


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
    train["progress"] = False
    values["train"] = train
    path = out / "train_config.toml"
    path.write_text(tomli_w.dumps(values))
    return path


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


def _run_one(config: Path, algo: str, seed: int, folder: Path) -> dict:
    command = _train_command(config, algo, seed, folder)
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    folder.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with (folder.parent / f"seed-{seed}.log").open("a") as log:
        finished = subprocess.run(command, stdout=log, stderr=subprocess.STDOUT, env=environment)
    wall = time.perf_counter() - start
    if finished.returncode != 0:
        raise ExperimentError(
            f"{algo} seed {seed} failed (exit {finished.returncode}); see {folder.parent / f'seed-{seed}.log'}; "
            "rerun the same command to resume it"
        )
    previous = json.loads((folder / DONE).read_text())["wall_s"] if (folder / DONE).exists() else 0.0
    record = {"algo": algo, "seed": seed, "wall_s": previous + wall}
    (folder / DONE).write_text(json.dumps(record))
    return record


def run_comparison(cfg: CompareConfig, out: Path, report: Callable[[str], None] = print) -> None:
    """Train every missing (algo, seed) run, in parallel processes; resumes interrupted ones."""
    from pomsrl.agents.config import ALGORITHMS as KNOWN

    unknown = [a for a in cfg.algos if a not in KNOWN]
    if unknown:
        raise ExperimentError(f"unknown algorithm(s) {', '.join(unknown)}; valid: {', '.join(KNOWN)}")
    if cfg.episodes < 2:
        raise ExperimentError(f"--episodes must be at least 2, got {cfg.episodes}")
    out.mkdir(parents=True, exist_ok=True)

    (out / "compare.json").write_text(json.dumps({**asdict(cfg), "commit": commit()}, indent=2))
    config = prepare_config(cfg, out)
    pending = [(a, s) for a in cfg.algos for s in cfg.seeds if not (run_dir(out, a, s) / DONE).exists()]
    done = len(cfg.algos) * len(cfg.seeds) - len(pending)
    report(f"{done} runs already finished, {len(pending)} to train in {out}")
    jobs = cfg.jobs or os.cpu_count() or 1
    failures = []
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(_run_one, config, a, s, run_dir(out, a, s)): (a, s) for a, s in pending}
        for future in as_completed(futures):
            algo, seed = futures[future]
            try:
                record = future.result()
                done += 1
                report(
                    f"[{done}/{len(cfg.algos) * len(cfg.seeds)}] {algo} seed {seed} "
                    f"finished in {record['wall_s']:.0f} s"
                )
            except ExperimentError as error:
                failures.append(str(error))
                report(f"failed: {error}")
    if failures:
        raise ExperimentError(f"{len(failures)} run(s) failed:\n" + "\n".join(failures))
