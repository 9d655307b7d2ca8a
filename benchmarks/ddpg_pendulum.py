"""DDPG on Pendulum-v1: training speed side by side with Stable-Baselines3, then learning quality.

Speed: our DDPG and SB3's DDPG with the same networks (400-300 actor and critic), batch 256,
one update per environment step, Gaussian noise 0.1, gamma 0.98, on the same environment, each
timed over the same number of steps (a random warm-up episode, then learning), alternating
rounds so a slow moment of the shared machine hits both. Env steps/s without learning too.

Quality: RL-Zoo's DDPG hyper-parameters for Pendulum-v1 (20k steps, learning starts at 10k,
400-300 nets, lr 1e-3, gamma 0.98, noise 0.1, batch 256); RL-Zoo reports -152 ± 94 after 20k
steps. Evaluated on 10 fixed evaluation episodes with the deterministic policy.

Run: ``python -m benchmarks.ddpg_pendulum`` (several minutes; ``--quick`` for a short check,
``--speed-only`` to skip the quality run).
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from benchmarks.report import Size, argument_parser, write_report

SPEED_STEPS = Size(full=1200, quick=400)
"""Steps per speed round: 6 episodes, 1 random warm-up + 5 learning (quick: 1 + 1)."""
LEARNING_STARTS = 200
ROUNDS = Size(full=3, quick=1)
ENV_STEPS = Size(full=20_000, quick=2_000)
QUALITY = Size(full=(20_000, 10_000), quick=(600, 200))
"""Total steps and learning_starts of the quality run (full: RL-Zoo's)."""
RL_ZOO_AGENT = {
    "actor_hidden": [400, 300],
    "critic_hidden": [400, 300],
    "actor_lr": 1e-3,
    "critic_lr": 1e-3,
    "gamma": 0.98,
    "noise_std": 0.1,
    "batch_size": 256,
}
"""RL-Zoo's DDPG hyper-parameters for Pendulum-v1 (the pomsrl defaults are tuned for car following)."""


def _ours_steps_per_s(seed: int, steps: int) -> float:
    from pomsrl.agents.config import config_from_dict
    from pomsrl.agents.metrics import MetricsLog
    from pomsrl.agents.training import Trainer

    cfg = config_from_dict(
        {
            "seed": seed,
            "agent": RL_ZOO_AGENT,
            "train": {
                "total_steps": steps,
                "learning_starts": LEARNING_STARTS,
                "progress": False,
                "checkpoint_every": 10 * steps,
            },
        }
    )
    with tempfile.TemporaryDirectory() as folder:
        trainer = Trainer(cfg, Path(folder))
        metrics = MetricsLog(Path(folder))
        started = time.perf_counter()
        while trainer.step < steps:
            trainer.advance(metrics)
        elapsed = time.perf_counter() - started
        metrics.close()
        trainer.close()
        return trainer.step / elapsed


def _sb3_steps_per_s(seed: int, steps: int) -> float:
    import gymnasium as gym
    from stable_baselines3 import DDPG
    from stable_baselines3.common.noise import NormalActionNoise

    env = gym.make("Pendulum-v1")
    model = DDPG(
        "MlpPolicy",
        env,
        learning_rate=1e-3,
        buffer_size=200_000,
        learning_starts=LEARNING_STARTS,
        batch_size=256,
        tau=0.005,
        gamma=0.98,
        train_freq=1,
        gradient_steps=1,
        action_noise=NormalActionNoise(np.zeros(1), 0.1 * np.ones(1)),
        policy_kwargs={"net_arch": [400, 300]},
        seed=seed,
        device="cpu",
        verbose=0,
    )
    started = time.perf_counter()
    model.learn(steps)
    return steps / (time.perf_counter() - started)


def _env_steps_per_s(steps: int) -> float:
    import gymnasium as gym

    env = gym.make("Pendulum-v1")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-2, 2, (steps, 1)).astype(np.float32)
    started = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - started)


def _quality(seed: int, total_steps: int, learning_starts: int) -> dict[str, float]:
    from pomsrl.agents.config import config_from_dict
    from pomsrl.agents.training import train

    folder = Path(tempfile.mkdtemp(prefix="ddpg-pendulum-"))
    try:
        cfg = config_from_dict(
            {
                "seed": seed,
                "agent": RL_ZOO_AGENT,
                "train": {
                    "total_steps": total_steps,
                    "learning_starts": learning_starts,
                    "eval_episodes": 10,
                    "checkpoint_every": total_steps,
                    "progress": False,
                },
            }
        )
        started = time.perf_counter()
        result = train(cfg, folder / "run")
        return {**result.evaluation, "train_s": time.perf_counter() - started}
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def main(quick: bool = False, speed_only: bool = False) -> None:
    rows = []
    ours, theirs = [], []
    rounds, speed_steps = ROUNDS(quick), SPEED_STEPS(quick)
    for round_ in range(rounds):
        ours.append(_ours_steps_per_s(round_, speed_steps))
        theirs.append(_sb3_steps_per_s(round_, speed_steps))
    # The machine is shared: the best round of each is the least disturbed, the median the typical.
    for label, pick in (("best", max), ("median", np.median)):
        ours_sps, sb3_sps = float(pick(ours)), float(pick(theirs))
        rows.append({"measure": f"train steps/s, pomsrl DDPG ({label} of {rounds})", "value": ours_sps})
        rows.append({"measure": f"train steps/s, SB3 DDPG ({label} of {rounds})", "value": sb3_sps})
        rows.append({"measure": f"speed ratio pomsrl / SB3 ({label})", "value": ours_sps / sb3_sps})
    env_sps = _env_steps_per_s(ENV_STEPS(quick))
    rows.append({"measure": "env steps/s (no learning)", "value": env_sps})
    if not speed_only:
        steps, starts = QUALITY(quick)
        quality = _quality(seed=0, total_steps=steps, learning_starts=starts)
        rows.append({"measure": f"eval return after {steps} steps (mean)", "value": quality["return_mean"]})
        rows.append({"measure": f"eval return after {steps} steps (std)", "value": quality["return_std"]})
        rows.append({"measure": "training wall time (s)", "value": quality["train_s"]})
    write_report(
        "ddpg_pendulum_speed" if speed_only else "ddpg_pendulum",
        rows,
        quick=quick,
        rounds={"ours": ours, "sb3": theirs},
        speed_steps=speed_steps,
        torch_threads=torch.get_num_threads(),
        rl_zoo_reference="DDPG Pendulum-v1: -152 +/- 94 after 20k steps",
    )


if __name__ == "__main__":
    parser = argument_parser(__doc__)
    parser.add_argument("--speed-only", action="store_true", help="skip the quality run")
    main(**vars(parser.parse_args()))
