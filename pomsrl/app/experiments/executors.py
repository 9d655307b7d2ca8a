"""Where an experiment's runs execute: this machine's cores (default) or a Ray cluster.

An experiment hands an executor a list of :class:`Task` (a module-level function and its
arguments, picklable) and gets one :class:`Outcome` per task back; a failing task is reported
with its log and never stops the others. Progress for the sweep as a whole (done, running,
failed, ETA) goes to the ``report`` callback as tasks finish.

- ``local``: a pool of ``jobs`` threads on this machine; each compare task runs its training
  as a child process, so the threads only wait.
- ``ray``: every task is a Ray task with ``num_cpus`` CPUs, on the cluster at ``address``
  (``ray start`` on each node; :func:`ray.init` with no address starts a local one). A task
  whose worker dies (a node lost, a ``kill -9``) is rescheduled by Ray (``max_retries``); the
  training runs resume from their last checkpoint and, being deterministic per seed, finish
  with the same numbers. Ray is an optional extra: ``pip install pomsrl[ray]``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, Protocol

from pomsrl.app.experiments.errors import ExperimentError

Report = Callable[[str], None]


@dataclass(frozen=True)
class Task:
    """One unit of a sweep: ``function(*args)``, named for progress and failure reports."""

    name: str
    function: Callable[..., Any]
    args: tuple[Any, ...]
    log: str = ""
    """Where the task's own log is, named when it fails."""


@dataclass(frozen=True)
class Outcome:
    """What a task returned, or why it failed."""

    task: Task
    value: Any = None
    error: str = ""

    @property
    def ok(self) -> bool:
        return not self.error


class SweepProgress:
    """Counts of a sweep and an ETA from the mean duration of the finished tasks."""

    def __init__(self, total: int, parallel: int, report: Report) -> None:
        self.total, self.parallel, self.report = total, max(1, parallel), report
        self.done = self.failed = 0
        self.durations: list[float] = []
        self.started = time.monotonic()

    def finished(self, outcome: Outcome, seconds: float) -> None:
        if outcome.ok:
            self.done += 1
            self.durations.append(seconds)
        else:
            self.failed += 1
        state = "finished" if outcome.ok else f"FAILED: {outcome.error}"
        self.report(f"[{self.line()}] {outcome.task.name} {state}")

    def line(self) -> str:
        left = self.total - self.done - self.failed
        running = min(left, self.parallel)
        text = f"{self.done}/{self.total} done, {running} running, {left - running} queued, {self.failed} failed"
        if self.durations and left:
            eta = sum(self.durations) / len(self.durations) * -(-left // self.parallel)
            text += f", ETA {eta / 60:.0f} min"
        return text


class Executor(Protocol):
    """Runs tasks and returns their outcomes in the order given."""

    parallel: int

    def run(self, tasks: Sequence[Task], report: Report) -> list[Outcome]: ...


class LocalExecutor:
    """``jobs`` tasks at a time in threads of this process."""

    def __init__(self, jobs: int) -> None:
        self.parallel = max(1, jobs)

    def run(self, tasks: Sequence[Task], report: Report) -> list[Outcome]:
        progress = SweepProgress(len(tasks), self.parallel, report)
        outcomes: dict[int, Outcome] = {}
        pool = ThreadPoolExecutor(max_workers=self.parallel)
        try:
            futures = {pool.submit(_timed, task): index for index, task in enumerate(tasks)}
            for future in as_completed(futures):
                outcome, seconds = future.result()
                outcomes[futures[future]] = outcome
                progress.finished(outcome, seconds)
        except BaseException:  # Ctrl-C: the queued tasks never start (the running ones are the caller's to stop)
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
        return [outcomes[i] for i in range(len(tasks))]


class RayExecutor:
    """Every task a Ray task on the cluster at ``address`` (None: a local Ray instance).

    :param cpus: CPUs each task reserves (its training runs one torch thread).
    :param retries: how often Ray reschedules a task whose worker died.
    """

    def __init__(self, address: str | None, cpus: float = 1.0, retries: int = 3) -> None:
        try:
            import ray
        except ImportError as error:
            raise ExperimentError("--executor ray needs Ray, an optional extra: pip install 'pomsrl[ray]'") from error
        self._ray = ray
        self.cpus, self.retries = cpus, retries
        if not ray.is_initialized():
            ray.init(address=address, include_dashboard=False, log_to_driver=False, configure_logging=False)
        self.parallel = max(1, int(ray.cluster_resources().get("CPU", 1) // cpus))

    def run(self, tasks: Sequence[Task], report: Report) -> list[Outcome]:
        ray = self._ray
        progress = SweepProgress(len(tasks), self.parallel, report)
        remote = ray.remote(num_cpus=self.cpus, max_retries=self.retries)(_timed_value)
        pending = {remote.remote(task.function, task.args): index for index, task in enumerate(tasks)}
        outcomes: dict[int, Outcome] = {}
        waiting = list(pending)
        while waiting:
            ready, waiting = ray.wait(waiting, num_returns=1)
            for reference in ready:
                index = pending[reference]
                try:
                    value, seconds = ray.get(reference)
                    outcome = Outcome(tasks[index], value)
                except Exception as error:  # noqa: BLE001 - a failed run is reported, the others go on
                    outcome, seconds = Outcome(tasks[index], error=_failure(tasks[index], error)), 0.0
                outcomes[index] = outcome
                progress.finished(outcome, seconds)
        return [outcomes[i] for i in range(len(tasks))]


def _timed_value(function: Callable[..., Any], args: tuple[Any, ...]) -> tuple[Any, float]:
    """``function(*args)`` and its duration (the body of every Ray task)."""
    started = time.monotonic()
    return function(*args), time.monotonic() - started


def _timed(task: Task) -> tuple[Outcome, float]:
    started = time.monotonic()
    try:
        return Outcome(task, task.function(*task.args)), time.monotonic() - started
    except Exception as error:  # noqa: BLE001 - a failed run is reported, the others go on
        return Outcome(task, error=_failure(task, error)), time.monotonic() - started


def _failure(task: Task, error: BaseException) -> str:
    text = str(error).strip().splitlines()[-1] if str(error).strip() else type(error).__name__
    return f"{text}" + (f" (log: {task.log})" if task.log else "")


EXECUTORS = ("local", "ray")
"""Executors by the name ``--executor`` takes."""


def make_executor(name: str, jobs: int, address: str | None) -> Executor:
    """The executor ``--executor`` names; ``jobs`` is the local pool size."""
    if name == "local":
        return LocalExecutor(jobs)
    if name == "ray":
        return RayExecutor(address)
    raise ExperimentError(f"unknown executor {name!r}; choose one of {', '.join(EXECUTORS)}")
