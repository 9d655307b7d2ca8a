"""Learning on the car-following task: quality and wall time of our agents beside SB3's SAC and TD3.

Every learner gets the same budget and schedule, read from the shipped ``car_following`` config
as this benchmark writes it to ``OUT/config.toml`` (``--steps`` environment steps over its
``n_envs`` environments, ``gradient_steps`` updates every ``train_freq`` vector steps, its batch
size, network sizes, gamma, exploration noise and ``learning_starts``), keeps the policy that
scores best on the validation seeds (evaluated every ``eval_every`` steps), and that policy is
scored on the same held-out test episodes, with the same reward, next to the IDM controller and
a car that stops in the lane. Our agents run as ``pomsrl train --config OUT/config.toml``;
SB3's in a worker process of this module. Runs go ``--jobs`` at a time (2: one per core), each
on one torch thread. A run counts as *safe* when none of its test episodes ended in a collision
or off the road.

Run: ``python -m benchmarks.learning_car_following`` (4 runs of 300k steps, about 30 minutes on 2
cores); ``--quick`` for a check that every learner runs (2000 steps, fewer and shorter
evaluations: :data:`SCHEDULE`); ``--seeds 0 1 2 3 4`` for the table of docs/agents.md. Runs
finished in the same ``--out`` under the same config (budget and schedule), ours and SB3's, are
reused (``result.json`` in the run folder; not by ``--quick``), so an interrupted call, or one
that adds seeds, trains only what is missing; an unfinished run is trained again from the start.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.report import Size, argument_parser, results_path, write_report

STEPS = Size(full=300_000, quick=2_000)
"""Environment steps per run (``--steps``)."""
SCHEDULE: Size[dict[str, int]] = Size(
    full={},
    quick={
        "learning_starts": 500,
        "eval_every": 1_000,
        "eval_episodes": 4,
        "confirm_candidates": 2,
        "confirm_episodes": 4,
        "checkpoint_every": 1_000,
    },
)
"""What changes in the shipped config's ``[train]`` table (full: nothing)."""
REUSE = Size(full=True, quick=False)
"""Whether runs finished under the same config are reused; a quick run checks the code as it is now."""
ALGOS = ("ddpg", "rrs-sddpg", "rper-sddpg", "pom-sddpg", "sb3-sac", "sb3-td3")
DEFAULT_ALGOS = ("ddpg", "pom-sddpg", "sb3-sac", "sb3-td3")
"""The plain learner and the paper's full method beside SB3's (``--algos`` adds the other two)."""


@functools.cache
def _schedule(config: Path) -> Any:
    """The benchmark's config (as ``ddpg``, see :func:`_config`): the schedule every learner shares."""
    from pomsrl.agents.config import load_config

    return load_config(config, algo="ddpg")


def _env(n: int) -> list[Any]:
    from pomsrl.carfollowing.env import CarFollowingEnv

    return [CarFollowingEnv() for _ in range(n)]


def _score(envs: list[Any], policy: Any, seed: int, episodes: int) -> dict[str, float]:
    from pomsrl.agents.evaluation import evaluate_policy, summarise

    return summarise(evaluate_policy(envs, policy, history=1, episodes=episodes, eval_seed=seed))


def _sb3_worker(algo: str, seed: int, steps: int, out: Path, config: Path) -> None:
    """Train SB3's SAC or TD3 on the task; keep the best validated policies, confirm them as our
    runs do, test the chosen one."""
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import DummyVecEnv

    from pomsrl.agents.selection import Candidate, Candidates, confirm

    torch.set_num_threads(1)
    schedule = _schedule(config)
    train, agent = schedule.train, schedule.agent
    envs = DummyVecEnv([lambda env=env: env for env in _env(train.n_envs)])
    common = {
        "buffer_size": 200_000,
        "learning_starts": train.learning_starts,
        "batch_size": agent.batch_size,
        "gamma": agent.gamma,
        "train_freq": train.train_freq,
        "gradient_steps": train.gradient_steps,
        "policy_kwargs": {"net_arch": list(agent.actor_hidden)},
        "seed": seed,
        "device": "cpu",
        "verbose": 0,
    }
    if algo == "sb3-sac":
        model = SAC("MlpPolicy", envs, **common)
    else:
        noise = NormalActionNoise(np.zeros(2), agent.noise_std * np.ones(2))
        model = TD3("MlpPolicy", envs, action_noise=noise, **common)
    eval_envs = _env(train.n_envs)

    def policy(observations: np.ndarray) -> np.ndarray:
        return model.predict(observations, deterministic=True)[0]

    kept = Candidates(train.confirm_candidates)  # chosen as our runs choose (pomsrl.agents.selection)

    class KeepBest(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % train.eval_every < train.n_envs:
                validation = _score(eval_envs, policy, train.validation_seed, train.eval_episodes)
                kept.offer(self.num_timesteps, validation, model.policy.state_dict())
            return True

    def confirmation(candidate: Candidate) -> dict[str, float]:
        model.policy.load_state_dict(candidate.policy)
        return _score(eval_envs, policy, train.confirm_seed, train.confirm_episodes)

    started = time.perf_counter()
    model.learn(steps, callback=KeepBest())
    # the final policy is a candidate too, as in our runs (offer ignores a step validated already)
    final = _score(eval_envs, policy, train.validation_seed, train.eval_episodes)
    kept.offer(model.num_timesteps, final, model.policy.state_dict())
    chosen = confirm(kept.best, confirmation)[0]
    wall = time.perf_counter() - started
    model.policy.load_state_dict(chosen.policy)
    test = _score(eval_envs, policy, train.eval_seed, train.eval_episodes)
    _finish(out, config, {"test": test, "wall_s": wall, "best_step": chosen.step, "steps": steps})


RESULT = "result.json"
"""A finished run's test summary, wall time and the hash of the config it ran under."""


def _config_hash(config: Path) -> str:
    return hashlib.sha256(config.read_bytes()).hexdigest()


def _finish(folder: Path, config: Path, result: dict[str, Any]) -> None:
    """Mark a run finished under ``config`` (what :func:`_finished` reads)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / RESULT).write_text(json.dumps({**result, "config_sha256": _config_hash(config)}))


def _finished(folder: Path, config: Path) -> dict[str, Any] | None:
    """The result of a run in ``folder`` finished under ``config``; None for none."""
    if not (folder / RESULT).exists():
        return None
    result = json.loads((folder / RESULT).read_text())
    return result if result.pop("config_sha256", None) == _config_hash(config) else None


def _run(algo: str, seed: int, steps: int, out: Path, reuse: bool) -> dict[str, Any]:
    """One run in its own process, or (``reuse``) the result of one finished under the same config;
    returns its held-out test summary and wall time."""
    folder = out / f"{algo}-seed{seed}"
    config = out / "config.toml"
    result = _finished(folder, config) if reuse else None
    if result is not None:
        return {"algo": algo, "seed": seed, **result}
    shutil.rmtree(folder, ignore_errors=True)  # unfinished, or under another config: `pomsrl train` wants a new folder
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    if algo.startswith("sb3-"):
        command = [
            sys.executable,
            "-m",
            "benchmarks.learning_car_following",
            "--worker",
            algo,
            "--seeds",
            str(seed),
            "--steps",
            str(steps),
            "--out",
            str(folder),
            "--config",
            str(config),
        ]
    else:
        command = [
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
    done = subprocess.run(command, env=environment, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{algo} seed {seed} failed:\n{done.stderr[-3000:]}")
    if not algo.startswith("sb3-"):  # the SB3 worker marks its run finished itself
        rows = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]
        test = next(row for row in rows if row["kind"] == "test")
        _finish(folder, config, {"test": test, "wall_s": _wall_of(done.stdout), "steps": steps})
    result = _finished(folder, config)
    if result is None:
        raise RuntimeError(f"{algo} seed {seed} ended without a result in {folder}")
    return {"algo": algo, "seed": seed, **result}


def _from_compare(out: Path, algo: str, seed: int) -> dict[str, Any]:
    """A finished run of a comparison folder (``OUT/<algo>/seed-<n>``): its test row and wall time."""
    folder = out / algo / f"seed-{seed}"
    rows = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]
    test = next(row for row in rows if row["kind"] == "test")
    return {
        "algo": algo,
        "seed": seed,
        "test": test,
        "wall_s": json.loads((folder / "done.json").read_text())["wall_s"],
    }


def _wall_of(stdout: str) -> float:
    """The wall time ``pomsrl train`` prints ("..., 512 s")."""
    first = stdout.splitlines()[0]
    return float(first.rsplit(",", 1)[1].strip().removesuffix(" s"))


def _config(out: Path, steps: int, schedule: dict[str, int]) -> Path:
    """The shipped car_following config with the benchmark's budget and schedule, in ``out``."""
    import tomllib

    import tomli_w

    from pomsrl.carfollowing.defaults import config_file

    values = tomllib.loads(config_file("car_following").read_text())
    values["train"].update(schedule, total_steps=steps, progress=False)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "config.toml"
    path.write_text(tomli_w.dumps(values))
    return path


def _row(name: str, summaries: list[dict[str, float]], walls: list[float]) -> dict[str, Any]:
    returns = np.array([s["return_mean"] for s in summaries])
    safe = sum(s["collisions"] + s["off_road"] == 0 for s in summaries)
    return {
        "learner": name,
        "runs": len(summaries),
        "test return (mean over runs)": float(returns.mean()),
        "std over runs": float(returns.std()),
        "safe runs": f"{safe}/{len(summaries)}",
        "crashed episodes": int(sum(s["collisions"] + s["off_road"] for s in summaries)),
        "violation rate": float(np.mean([s["violation_rate"] for s in summaries])),
        "wall min/run": float(np.mean(walls)) / 60 if walls else float("nan"),
    }


def main(quick: bool = False, argv: Sequence[str] = ()) -> None:
    """One call of the benchmark; ``argv`` holds the options of the command line (``--quick`` too)."""
    parser = argument_parser(__doc__)
    parser.add_argument("--steps", type=int, default=None, help=f"per run (default {STEPS.full}, quick {STEPS.quick})")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--algos", nargs="+", default=list(DEFAULT_ALGOS), choices=ALGOS)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None, help="default: results/learning_car_following[-quick]/")
    parser.add_argument(
        "--runs-from",
        type=Path,
        default=None,
        metavar="COMPARE_OUT",
        help="take our agents' runs from a finished `pomsrl experiment compare` folder with the same "
        "budget instead of training them again (they are deterministic per seed)",
    )
    parser.add_argument("--worker", choices=("sb3-sac", "sb3-td3"), help=argparse.SUPPRESS)
    parser.add_argument("--config", type=Path, help=argparse.SUPPRESS)  # the worker's schedule
    args = parser.parse_args(list(argv))
    quick = quick or args.quick
    steps = STEPS(quick) if args.steps is None else args.steps
    if args.worker:
        _sb3_worker(args.worker, args.seeds[0], steps, args.out, args.config)
        return
    out = results_path("learning_car_following", quick).with_suffix("") if args.out is None else args.out
    config = _config(out, steps, SCHEDULE(quick))
    reused = (
        []
        if args.runs_from is None
        else [_from_compare(args.runs_from, a, s) for a in args.algos if not a.startswith("sb3-") for s in args.seeds]
    )
    jobs = [
        (algo, seed) for seed in args.seeds for algo in args.algos if args.runs_from is None or algo.startswith("sb3-")
    ]
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        results = reused + list(pool.map(lambda job: _run(job[0], job[1], steps, out, REUSE(quick)), jobs))
    from pomsrl.carfollowing.baselines import baseline_policy

    schedule = _schedule(config)
    train, agent = schedule.train, schedule.agent
    envs = _env(train.n_envs)
    rows = [
        _row(name, [_score(envs, baseline_policy(name, envs[0]), train.eval_seed, train.eval_episodes)], [])
        for name in ("idm", "stop")
    ]
    for algo in args.algos:
        mine = [r for r in results if r["algo"] == algo]
        rows.append(_row(algo, [r["test"] for r in mine], [r["wall_s"] for r in mine]))
    write_report(
        "learning_car_following",
        rows,
        quick=quick,
        steps=steps,
        seeds=args.seeds,
        runs=results,
        schedule={
            "n_envs": train.n_envs,
            "train_freq": train.train_freq,
            "gradient_steps": train.gradient_steps,
            "batch": agent.batch_size,
            "hidden": list(agent.actor_hidden),
            **SCHEDULE(quick),
        },
    )


if __name__ == "__main__":
    main(argv=sys.argv[1:])
