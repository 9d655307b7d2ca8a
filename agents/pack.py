"""A pack: K runs of one algorithm and config, differing only in their seed, trained in one process.

On this machine a run's time goes mostly to its learning updates, and an update of these small
networks is bound by per-operation overhead (ddpg) or by the first layer's products (pom-sddpg);
K updates as one batched update (:class:`~pomsrl.agents.packed.PackedDDPG`, the packed variant
the learners' table names for ``"ddpg"``, :mod:`pomsrl.agents.learners`) share that overhead
and run the products at a better rate. Everything else stays per run: each member is a
:class:`~pomsrl.agents.training.Trainer` with its own environments, replay buffer, noise,
generators, counters, validation, confirmation, metrics and run folder, and its network starts
as a single run of its seed would. So a member's folder is a run folder like any other
(``pomsrl evaluate`` and ``experiment report`` cannot tell), and its checkpoints are single-run
checkpoints.

The members advance in lockstep: one vector step each (their policies act in one batched pass),
then, when due, one packed round of updates on their own minibatches. Their schedules are the
same config's, so validations and checkpoints fall on the same steps.

**Checkpoints of a pack** must all be of one step, or the pack could not go on in lockstep after
a kill. Each member writes ``checkpoint.next-STEP.pt``; then the pack's manifest
(``pack-SEEDS.pt`` beside the member folders, with the global generators) is replaced
atomically, which commits the step; then each member's file is renamed to ``checkpoint.pt``. A
resume finishes an interrupted commit (renames the files of the manifest's step) and drops
files of an uncommitted one, so every member restarts from the manifest's step, and the pack
continues exactly as the uninterrupted one would have.
"""

from __future__ import annotations

import json
import logging
import os
import re
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w
import torch

from pomsrl.agents.checkpoint import CHECKPOINT_NAME, load_checkpoint, save_checkpoint
from pomsrl.agents.config import RunConfig, config_to_dict
from pomsrl.agents.errors import AgentConfigError, CheckpointError
from pomsrl.agents.learners import PackedLearner, UpdateResult, pack_factory
from pomsrl.agents.metrics import MetricsLog
from pomsrl.agents.packed import member_generator
from pomsrl.agents.replay import ReplaySample, sample_stacked
from pomsrl.agents.seeding import global_rng_states, set_global_rng_states
from pomsrl.agents.training import (
    CONFIG_NAME,
    TRAINING,
    Trainer,
    TrainingProgress,
    TrainResult,
    load_run_config,
    restart_in_place,
)
from pomsrl.folder_claim import claim_folder

log = logging.getLogger(__name__)

NOISE_GENERATOR = "noise_generator"
"""The key of a member's target-noise generator state in its agent state."""
MEMBER_LINK = "pack.json"
"""In each member folder: which pack it belongs to (``--resume MEMBER`` resumes the pack)."""
_NEXT = re.compile(r"^checkpoint\.next-(\d+)\.pt$")


def member_folder(pack_dir: Path, seed: int) -> Path:
    """Where the run of ``seed`` lives in a pack folder (the layout of ``experiment compare``)."""
    return pack_dir / f"seed-{seed}"


def manifest_name(seeds: Sequence[int]) -> str:
    """The manifest of the pack of ``seeds``: several packs may share one folder."""
    return f"pack-{'-'.join(map(str, seeds))}.pt"


class PackMember:
    """Member ``index`` of a packed learner, as the :class:`~pomsrl.agents.learners.Learner` its Trainer calls.

    The trainer acts with it in evaluations, saves and loads its state in single-run formats, and
    sets its input statistics; its updates are the pack's (:meth:`PackTrainer.train_round`).
    """

    def __init__(self, pack: PackedLearner, index: int) -> None:
        self.pack, self.index = pack, index

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.pack.act_member(self.index, obs)

    def update(self, batch: ReplaySample) -> UpdateResult:
        raise TypeError("a pack member updates with its pack, all members at once (PackTrainer.train_round)")

    def policy_state(self) -> dict[str, Any]:
        return self.pack.member_policy_state(self.index)

    def load_policy(self, policy: dict[str, Any]) -> None:
        self.pack.load_member_policy(self.index, policy)

    def state_dict(self) -> dict[str, Any]:
        # with the member's noise generator: a single run keeps that stream in the global
        # generator, whose state its checkpoint holds, a member in a generator of its own
        return {**self.pack.member_state_dict(self.index), NOISE_GENERATOR: self.pack.member_rng_state(self.index)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.pack.load_member_state_dict(self.index, state)
        if NOISE_GENERATOR not in state:
            raise CheckpointError(
                "this checkpoint was written by a run trained alone: it resumes alone (pomsrl train --resume RUN_DIR)"
            )
        self.pack.set_member_rng_state(self.index, state[NOISE_GENERATOR])

    def set_input_statistics(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        self.pack.set_member_input_statistics(self.index, mean, std)


class PackTrainer:
    """The members of one pack and the packed learner they share.

    :param configs: one resolved config per member, equal but for the seed.
    :param pack_dir: the folder holding the member folders and the manifest.
    """

    def __init__(self, configs: Sequence[RunConfig], pack_dir: Path) -> None:
        _check_packable(configs)
        self.pack_dir = pack_dir
        self.seeds = [cfg.seed for cfg in configs]
        self.manifest = manifest_name(self.seeds)
        self.members: list[Trainer] = []
        generators = []
        try:
            for cfg in configs:  # each seeds the global generators before building its networks, as a run does
                self.members.append(Trainer(cfg, member_folder(pack_dir, cfg.seed)))
                generators.append(member_generator())  # the noise stream its single run would draw
            pack = pack_factory(configs[0].agent.learner)
            self.agent = pack([member.agent for member in self.members], generators)
        except BaseException:
            self.close()
            raise
        for index, member in enumerate(self.members):
            member.agent = PackMember(self.agent, index)
        self.cfg = configs[0]

    @property
    def step(self) -> int:
        return self.members[0].step

    def advance(self, metrics: Sequence[MetricsLog]) -> list[dict[str, Any]]:
        """One vector step of every member, a packed round of updates when due, then validations
        and checkpoints (committed together). Returns the rows of the episodes that finished."""
        before = self.step
        observations = [member.observations() for member in self.members]
        policy_actions: Sequence[np.ndarray | None]
        if self.members[0].warming_up:
            policy_actions = [None] * len(self.members)
        else:
            policy_actions = list(self.agent.act(np.stack(observations)))
        rows = [
            row
            for member, log_, obs, acts in zip(self.members, metrics, observations, policy_actions)
            for row in member.collect(log_, obs, acts)
        ]
        if self.members[0].update_due():
            self.train_round()
        self._finish_steps(metrics, before)
        return rows

    def train_round(self) -> None:
        """``gradient_steps`` packed updates, each on one minibatch of every member's own buffer."""
        batch_size = self.cfg.agent.batch_size
        for _ in range(self.cfg.train.gradient_steps):
            batch = sample_stacked([member.buffer for member in self.members], batch_size)
            result = self.agent.update(batch)
            critic_losses = result.critic_losses.tolist()
            actor_losses = None if result.actor_losses is None else result.actor_losses.tolist()
            for index, member in enumerate(self.members):
                member.buffer.update_priorities(batch.indices[index], result.td_errors[index])
                actor_loss = None if actor_losses is None else actor_losses[index]
                member.record_update(critic_losses[index], actor_loss)

    def _finish_steps(self, metrics: Sequence[MetricsLog], before: int) -> None:
        self._checkpoint_as_pending()
        checkpointed = [member.finish_step(log_, before) for member, log_ in zip(self.members, metrics)]
        if any(checkpointed):  # the members share the schedule: all or none did
            self._commit()

    def checkpoint(self) -> None:
        """Every member's checkpoint at the current step, committed as one."""
        self._checkpoint_as_pending()
        for member in self.members:
            member.checkpoint()
        self._commit()

    def _checkpoint_as_pending(self) -> None:
        """Let the members' checkpoints of this step go to its pending name, not ``checkpoint.pt``."""
        for member in self.members:
            member.checkpoint_name = _next_name(self.step)

    def _commit(self) -> None:
        name = _next_name(self.step)
        save_checkpoint(
            self.pack_dir,
            {"step": self.step, "seeds": self.seeds, "rng": global_rng_states()},
            name=self.manifest,
        )
        for member in self.members:
            os.replace(member.run_dir / name, member.run_dir / CHECKPOINT_NAME)

    def restore(self) -> None:
        """Bring every member back to the manifest's step (finishing or dropping a torn commit)."""
        manifest = load_checkpoint(self.pack_dir, self.manifest)
        step = int(manifest["step"])
        for member in self.members:
            settle_commit(member.run_dir, step)
        for member in self.members:
            payload = load_checkpoint(member.run_dir)
            member.restore(payload)
            if member.step != step:  # each file checks itself; this checks that they belong together
                raise CheckpointError(
                    f"{member.run_dir / CHECKPOINT_NAME} is of step {member.step}, the pack's manifest "
                    f"{self.pack_dir / self.manifest} of step {step}: the files of this pack do not belong together "
                    "(copied in from elsewhere?); restore the member's file of that step, or train the pack again"
                )
        set_global_rng_states(manifest["rng"])  # the pack's, after each member set its own

    def run(self, metrics: Sequence[MetricsLog]) -> list[TrainResult]:
        """Train every member to train.total_steps, then conclude each as a single run does."""
        train = self.cfg.train
        with TrainingProgress(train.total_steps, self.step, train.progress) as progress:
            while self.step < train.total_steps:
                before = self.step
                rows = self.advance(metrics)
                done = sum(member.episodes_done for member in self.members)
                progress.advanced(self.step - before, rows, done)
        for member, log_ in zip(self.members, metrics):
            member.validate_last(log_)
        self.checkpoint()
        return [member.conclude(log_) for member, log_ in zip(self.members, metrics)]

    def close(self) -> None:
        for member in self.members:
            member.close()


def _next_name(step: int) -> str:
    return f"checkpoint.next-{step}.pt"


def settle_commit(run_dir: Path, step: int) -> None:
    """Leave ``run_dir/checkpoint.pt`` at the committed ``step``: rename that step's pending file,
    delete pending files of later (uncommitted) steps."""
    for path in run_dir.iterdir():
        match = _NEXT.match(path.name)
        if match is None:
            continue
        if int(match.group(1)) == step:
            os.replace(path, run_dir / CHECKPOINT_NAME)
        else:
            path.unlink()


def _check_packable(configs: Sequence[RunConfig]) -> None:
    """Members must differ in their seed only (one schedule, one network shape, one algorithm)."""
    if not configs:
        raise AgentConfigError("a pack needs at least one seed")
    pack_factory(configs[0].agent.learner)  # refuses a learner without a packed variant before any env starts
    seeds = [cfg.seed for cfg in configs]
    if len(set(seeds)) != len(seeds):
        raise AgentConfigError(f"a pack trains each seed once; got seeds {seeds}")
    first = config_to_dict(replace(configs[0], seed=0))
    for cfg in configs[1:]:
        if config_to_dict(replace(cfg, seed=0)) != first:
            raise AgentConfigError(f"the configs of a pack may differ in their seed only; seed {cfg.seed}'s differs")


def train_pack(cfg: RunConfig, seeds: Sequence[int], pack_dir: str | Path) -> list[TrainResult]:
    """Train ``cfg`` once per seed, as one pack, into ``pack_dir/seed-N`` (each refused if it holds
    a run, or if another process writes it: :func:`~pomsrl.folder_claim.claim_folder`)."""
    pack_dir = Path(pack_dir)
    configs = [replace(cfg, seed=seed) for seed in seeds]
    _check_packable(configs)  # before any folder is written
    folders = [member_folder(pack_dir, seed) for seed in seeds]
    with _claimed(folders):
        return _train_new_pack(configs, seeds, pack_dir, folders)


@contextmanager
def _claimed(folders: Sequence[Path]) -> Iterator[None]:
    """Claim every member's folder for this process (:mod:`pomsrl.folder_claim`), until the block ends."""
    with ExitStack() as claims:
        for folder in folders:
            claims.enter_context(claim_folder(folder, TRAINING))
        yield


def _train_new_pack(
    configs: Sequence[RunConfig], seeds: Sequence[int], pack_dir: Path, folders: Sequence[Path]
) -> list[TrainResult]:
    taken = [str(folder) for folder in folders if (folder / CONFIG_NAME).exists()]
    if taken:
        raise AgentConfigError(
            f"{', '.join(taken)} already hold(s) a run; continue with --resume {taken[0]} or choose another --out"
        )
    for config, folder in zip(configs, folders):
        (folder / CONFIG_NAME).write_text(tomli_w.dumps(config_to_dict(config)))
        link = {"manifest": f"../{manifest_name(list(seeds))}", "seeds": list(seeds)}
        (folder / MEMBER_LINK).write_text(json.dumps(link))
    return _run(PackTrainer(configs, pack_dir), resume=False)


def pack_of(run_dir: Path) -> tuple[Path, list[int]] | None:
    """The pack folder and seeds of the run in ``run_dir``, or None for a run trained alone."""
    link = run_dir / MEMBER_LINK
    if not link.is_file():
        return None
    entry = json.loads(link.read_text())
    return (run_dir / entry["manifest"]).parent.resolve(), [int(seed) for seed in entry["seeds"]]


def resume_pack(pack_dir: Path, seeds: Sequence[int]) -> list[TrainResult]:
    """Continue the pack of ``seeds`` in ``pack_dir`` from its last committed checkpoint; a pack
    stopped before its first commit starts again from step 0 (as a single run does). Refused while
    another process writes a member's folder (:func:`~pomsrl.folder_claim.claim_folder`)."""
    folders = [member_folder(pack_dir, seed) for seed in seeds]
    with _claimed(folders):
        return _resume_claimed_pack(pack_dir, seeds, folders)


def _resume_claimed_pack(pack_dir: Path, seeds: Sequence[int], folders: Sequence[Path]) -> list[TrainResult]:
    if not (pack_dir / manifest_name(seeds)).is_file():
        started = all((folder / CONFIG_NAME).is_file() for folder in folders)
        if not started or any((folder / CHECKPOINT_NAME).exists() for folder in folders):
            raise CheckpointError(
                f"{pack_dir} holds no {manifest_name(seeds)}: the pack of seeds {', '.join(map(str, seeds))} "
                f"committed no checkpoint yet and its seed folders are incomplete: remove its seed folders and train "
                f"again; or this member folder was moved away from its pack (resume the pack where its manifest is)"
            )
        configs = [load_run_config(folder) for folder in folders]
        for folder in folders:
            restart_in_place(folder)  # pending checkpoint files included: no step was committed
        return _run(PackTrainer(configs, pack_dir), resume=False)
    configs = [load_run_config(folder) for folder in folders]
    return _run(PackTrainer(configs, pack_dir), resume=True)


def _run(trainer: PackTrainer, resume: bool) -> list[TrainResult]:
    metrics: list[MetricsLog] = []
    try:
        if resume:
            trainer.restore()
            log.info("resuming the pack of seeds %s in %s at step %d", trainer.seeds, trainer.pack_dir, trainer.step)
        for member in trainer.members:
            metrics.append(MetricsLog(member.run_dir, keep_until=member.step if resume else None))
        return trainer.run(metrics)
    finally:
        for log_ in metrics:
            log_.close()
        trainer.close()


__all__ = ["PackTrainer", "train_pack", "resume_pack", "pack_of", "member_folder", "manifest_name"]
