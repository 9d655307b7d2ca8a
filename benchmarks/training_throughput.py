"""Training throughput: environment steps per second summed over the runs, single runs against packs.

The question behind packs (:mod:`pomsrl.agents.pack`): how many runs of the shipped car-following
config one core trains, in steps per second of all of them together, when K seeds share one
process and their updates are batched. Each cell trains K runs of a variant (:data:`VARIANTS`) on the default
scenario past the warm-up (so the buffers hold ``FILL`` transitions per run and updates run on
the shipped schedule), then times ``ROUNDS`` vector steps with their updates; validation and
checkpoints are off in the timed part. ``K = 1 (alone)`` is today's single-run Trainer; the
packs are PackTrainers. "1 core" runs one process, "2 cores" two identical processes at once
(their steps summed), each on one torch thread, all in this invocation.
Run: ``python -m benchmarks.training_throughput [--quick]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from benchmarks.report import Size, argument_parser, write_report

VARIANTS = {"ddpg": ("ddpg", "dense"), "pom-sddpg": ("pom-sddpg", "dense"), "pom-sddpg, pool": ("pom-sddpg", "pool")}
"""Each row's algorithm and ``agent.history_encoder``; a variant's "x alone" is against its
algorithm's single run with today's dense networks."""
PACKS = Size(full=(1, 2, 5, 10), quick=(2,))
FILL = Size(full=10_000, quick=400)
"""Warm-up steps per run before timing (random actions; the buffers hold this many transitions)."""
ROUNDS = Size(full=150, quick=4)
"""Timed vector steps (each n_envs environment steps per run, and the shipped updates); the
update time per run counts the whole round (sampling, the update, new priorities)."""


def _config(variant: str, fill: int, seed: int = 0):
    from pomsrl.agents.config import load_config
    from pomsrl.carfollowing.defaults import config_file

    algo, encoder = VARIANTS[variant]
    cfg = load_config(config_file("car_following"), algo, seed)
    cfg = dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, history_encoder=encoder))
    train = dataclasses.replace(
        cfg.train,
        total_steps=10**9,
        learning_starts=fill,
        eval_every=0,
        checkpoint_every=10**9,
        progress=False,
        torch_threads=1,
    )
    return dataclasses.replace(cfg, train=train)


def measure(variant: str, runs: int, alone: bool, fill: int, rounds: int) -> dict[str, float]:
    """Steps per second of ``runs`` runs (a pack, or one Trainer when ``alone``) after the warm-up."""
    from pomsrl.agents.metrics import MetricsLog
    from pomsrl.agents.pack import PackTrainer, member_folder
    from pomsrl.agents.training import Trainer

    cfg = _config(variant, fill)
    with tempfile.TemporaryDirectory() as folder:
        root = Path(folder)
        if alone:
            (root / "run").mkdir()
            trainer = Trainer(cfg, root / "run")
            members, advance = [trainer], trainer.advance
        else:
            configs = [dataclasses.replace(cfg, seed=seed) for seed in range(runs)]
            for seed in range(runs):
                member_folder(root, seed).mkdir()
            pack = PackTrainer(configs, root)
            members, advance = pack.members, pack.advance  # type: ignore[assignment]
        update_s = [0.0]  # in the rounds of updates: sampling, the update(s), new priorities

        def timed(round_: Callable[[], None]) -> Callable[[], None]:
            def wrapper() -> None:
                started = time.perf_counter()
                round_()
                update_s[0] += time.perf_counter() - started

            return wrapper

        if alone:
            trainer._train_round = timed(trainer._train_round)  # type: ignore[method-assign]
        else:
            pack.train_round = timed(pack.train_round)  # type: ignore[method-assign]
        logs = [MetricsLog(member.run_dir) for member in members]
        arg = logs[0] if alone else logs
        try:
            while members[0].step <= fill:
                advance(arg)  # type: ignore[arg-type]
            steps, updates = members[0].step, members[0].updates
            update_s[0] = 0.0
            started = time.perf_counter()
            for _ in range(rounds):
                advance(arg)  # type: ignore[arg-type]
            seconds = time.perf_counter() - started
            per_run_steps = members[0].step - steps
            per_run_updates = members[0].updates - updates
        finally:
            for log in logs:
                log.close()
            for member in members:
                member.close()
    return {
        "steps_per_s": per_run_steps * runs / seconds,
        "ms_per_update_per_run": update_s[0] / max(1, per_run_updates) / runs * 1e3,
    }


def _start(variant: str, runs: int, alone: bool, fill: int, rounds: int) -> subprocess.Popen[str]:
    arguments = [variant, str(runs), "alone" if alone else "pack", str(fill), str(rounds)]
    return subprocess.Popen(
        [sys.executable, "-m", "benchmarks.training_throughput", "--worker", *arguments],
        stdout=subprocess.PIPE,
        text=True,
    )


def _cell(variant: str, runs: int, alone: bool, fill: int, rounds: int, processes: int) -> dict[str, float]:
    """Start ``processes`` identical workers at once; their steps per second summed."""
    workers = [_start(variant, runs, alone, fill, rounds) for _ in range(processes)]
    results = []
    for worker in workers:
        out, _ = worker.communicate()
        if worker.returncode != 0:
            raise RuntimeError(f"worker {variant} K={runs} exited {worker.returncode}")
        results.append(json.loads(out.strip().splitlines()[-1]))
    return {
        "steps_per_s": sum(r["steps_per_s"] for r in results),
        "ms_per_update_per_run": sum(r["ms_per_update_per_run"] for r in results) / len(results),
    }


def main(quick: bool = False) -> None:
    fill, rounds = FILL(quick), ROUNDS(quick)
    rows = []
    baselines: dict[tuple[str, int], float] = {}  # (algorithm, cores): its single dense run's steps/s
    for variant, (algo, encoder) in VARIANTS.items():
        cases = [*([(1, True)] if encoder == "dense" else []), *((runs, False) for runs in PACKS(quick))]
        for runs, alone in cases:
            row: dict[str, object] = {"runs of": variant, "K": f"{runs} (alone)" if alone else f"{runs} (pack)"}
            for cores in (1, 2):
                cell = _cell(variant, runs, alone, fill, rounds, cores)
                baseline = baselines.setdefault((algo, cores), cell["steps_per_s"])
                row[f"steps/s, {cores} core(s)"] = cell["steps_per_s"]
                row[f"x alone, {cores} core(s)"] = cell["steps_per_s"] / baseline
                row[f"ms/update/run, {cores} core(s)"] = cell["ms_per_update_per_run"]
            rows.append(row)
    write_report("training_throughput", rows, quick=quick, fill=fill, rounds=rounds)


if __name__ == "__main__":
    parser = argument_parser(__doc__)
    parser.add_argument("--worker", nargs=5, metavar=("VARIANT", "K", "MODE", "FILL", "ROUNDS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        variant, runs, mode, fill, rounds = args.worker
        print(json.dumps(measure(variant, int(runs), mode == "alone", int(fill), int(rounds))))
    else:
        main(args.quick)
