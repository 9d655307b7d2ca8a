"""Learning on the car-following task: quality and wall time of our agents beside SB3's SAC and TD3.

Every learner gets the same budget and schedule, read from the shipped ``car_following`` config
(``--steps`` environment steps over its ``n_envs`` environments, ``gradient_steps`` updates every
``train_freq`` vector steps, its batch size, network sizes, gamma, exploration noise and
``learning_starts``), keeps the policy that scores best on the validation seeds (evaluated every
``eval_every`` steps), and that policy is scored on the same held-out test episodes, with the
same reward, next to the IDM controller and a car that stops in the lane. Our agents run as
``pomsrl train --config car_following``; SB3's in a worker process of this module. Runs go
``--jobs`` at a time (2: one per core), each on one torch thread. A run counts as *safe* when
none of its test episodes ended in a collision or off the road.

Run: ``python -m benchmarks.learning_car_following`` (4 runs of 300k steps, about 30 minutes on 2
cores); ``--steps 20000 --algos ddpg sb3-sac`` for a quick check; ``--seeds 0 1 2 3 4`` for the
table of docs/agents.md. SB3 runs finished in the same ``--out`` with the same ``--steps`` are
reused, so an interrupted call, or one that adds seeds, trains only what is missing.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.report import RESULTS_DIR, write_report

ALGOS = ("ddpg", "rrs-sddpg", "rper-sddpg", "pom-sddpg", "sb3-sac", "sb3-td3")
DEFAULT_ALGOS = ("ddpg", "pom-sddpg", "sb3-sac", "sb3-td3")
"""The plain learner and the paper's full method beside SB3's (``--algos`` adds the other two)."""


@functools.cache
def _shipped() -> Any:
    """The shipped ``car_following`` config (as ``ddpg``): the schedule every learner here shares."""
    from pomsrl.agents.config import load_config
    from pomsrl.carfollowing.defaults import config_file

    return load_config(config_file("car_following"), algo="ddpg")


def _env(n: int) -> list[Any]:
    from pomsrl.carfollowing.env import CarFollowingEnv

    return [CarFollowingEnv() for _ in range(n)]


def _score(envs: list[Any], policy: Any, seed: int, episodes: int | None = None) -> dict[str, float]:
    from pomsrl.agents.evaluation import evaluate_policy, summarise

    episodes = episodes or _shipped().train.eval_episodes
    return summarise(evaluate_policy(envs, policy, history=1, episodes=episodes, eval_seed=seed))


def _sb3_worker(algo: str, seed: int, steps: int, out: Path) -> None:
    """Train SB3's SAC or TD3 on the task; keep the best validated policies, confirm them as our
    runs do, test the chosen one."""
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import DummyVecEnv

    from pomsrl.agents.selection import Candidate, Candidates, confirm

    torch.set_num_threads(1)
    shipped = _shipped()
    train, agent = shipped.train, shipped.agent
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
                validation = _score(eval_envs, policy, train.validation_seed)
                kept.offer(self.num_timesteps, validation, model.policy.state_dict())
            return True

    def confirmation(candidate: Candidate) -> dict[str, float]:
        model.policy.load_state_dict(candidate.policy)
        return _score(eval_envs, policy, train.confirm_seed, train.confirm_episodes)

    started = time.perf_counter()
    model.learn(steps, callback=KeepBest())
    # the final policy is a candidate too, as in our runs (offer ignores a step validated already)
    kept.offer(model.num_timesteps, _score(eval_envs, policy, train.validation_seed), model.policy.state_dict())
    chosen = confirm(kept.best, confirmation)[0]
    wall = time.perf_counter() - started
    model.policy.load_state_dict(chosen.policy)
    test = _score(eval_envs, policy, train.eval_seed)
    out.mkdir(parents=True, exist_ok=True)
    result = {"test": test, "wall_s": wall, "best_step": chosen.step, "steps": steps}
    (out / "result.json").write_text(json.dumps(result))


def _run(algo: str, seed: int, steps: int, out: Path) -> dict[str, Any]:
    """One run in its own process; returns its held-out test summary and wall time."""
    folder = out / f"{algo}-seed{seed}"
    finished = folder / "result.json"
    if algo.startswith("sb3-") and finished.exists():
        result = json.loads(finished.read_text())
        if result.get("steps") == steps:  # a finished run of this budget in the same --out: reused
            return {"algo": algo, "seed": seed, **result}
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
        ]
    else:
        config = out / "config.toml"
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
    if algo.startswith("sb3-"):
        result = json.loads((folder / "result.json").read_text())
        return {"algo": algo, "seed": seed, **result}
    rows = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines()]
    test = next(row for row in rows if row["kind"] == "test")
    return {"algo": algo, "seed": seed, "test": test, "wall_s": _wall_of(done.stdout)}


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


def _config(out: Path, steps: int) -> None:
    """The shipped car_following config with the benchmark's budget."""
    import tomllib

    import tomli_w

    from pomsrl.carfollowing.defaults import config_file

    values = tomllib.loads(config_file("car_following").read_text())
    values["train"].update(total_steps=steps, progress=False)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.toml").write_text(tomli_w.dumps(values))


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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--algos", nargs="+", default=list(DEFAULT_ALGOS), choices=ALGOS)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=RESULTS_DIR / "learning_car_following")
    parser.add_argument(
        "--runs-from",
        type=Path,
        default=None,
        metavar="COMPARE_OUT",
        help="take our agents' runs from a finished `pomsrl experiment compare` folder with the same "
        "budget instead of training them again (they are deterministic per seed)",
    )
    parser.add_argument("--worker", choices=("sb3-sac", "sb3-td3"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv if argv is not None else [])
    if args.worker:
        _sb3_worker(args.worker, args.seeds[0], args.steps, args.out)
        return
    _config(args.out, args.steps)
    reused = (
        []
        if args.runs_from is None
        else [_from_compare(args.runs_from, a, s) for a in args.algos if not a.startswith("sb3-") for s in args.seeds]
    )
    jobs = [
        (algo, seed) for seed in args.seeds for algo in args.algos if args.runs_from is None or algo.startswith("sb3-")
    ]
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        results = reused + list(pool.map(lambda job: _run(job[0], job[1], args.steps, args.out), jobs))
    from pomsrl.carfollowing.baselines import baseline_policy

    shipped = _shipped()
    train, agent = shipped.train, shipped.agent
    envs = _env(train.n_envs)
    rows = [_row(name, [_score(envs, baseline_policy(name, envs[0]), train.eval_seed)], []) for name in ("idm", "stop")]
    for algo in args.algos:
        mine = [r for r in results if r["algo"] == algo]
        rows.append(_row(algo, [r["test"] for r in mine], [r["wall_s"] for r in mine]))
    write_report(
        "learning_car_following",
        rows,
        steps=args.steps,
        seeds=args.seeds,
        runs=results,
        schedule={
            "n_envs": train.n_envs,
            "train_freq": train.train_freq,
            "gradient_steps": train.gradient_steps,
            "batch": agent.batch_size,
            "hidden": list(agent.actor_hidden),
        },
    )


if __name__ == "__main__":
    main(sys.argv[1:])
