"""A task file: what turns a scenario into a safe-RL environment (docs/tasks.md).

A scenario says what the FMUs are, how they are wired and which signals and actions they
expose; a task says what a learner sees of it, what it is rewarded for, when an episode ends and
which pSTL specification the monitor watches. Both are TOML, so a researcher with a robot arm, a
drone or a plant as FMUs writes two files and no code. Every expression (a reward term, an added
termination condition) is arithmetic over the scenario's named signals, in the scenario files'
own language (:mod:`pomsrl.cosim.expressions`), compiled once; the spec is pSTL
(docs/pstl.md). :func:`load_task` checks all of it against the scenario before any FMU runs, so a
misspelt signal is an error naming the table and the key, not a KeyError mid-episode.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pomsrl.cosim.errors import ScenarioError
from pomsrl.cosim.scenario import Scenario, load_scenario
from pomsrl.cosim.shipped import shipped_scenarios
from pomsrl.errors import PomsrlError, check_known_keys
from pomsrl.paths import find_file, read_text, shipped

if TYPE_CHECKING:
    from pomsrl.monitor import DerivedSignal

SHIPPED_DIR = Path(__file__).resolve().parent / "shipped"
"""The task files shipped with pomsrl (``cartpole``, ``car_following``), by file name."""
TRAINING_CONFIGS_DIR = SHIPPED_DIR / "configs"
"""The training configs shipped for them, by file name (``[training] config = "cartpole"``)."""

TASK_ENV_ID = "pomsrl/Task-v0"
"""The Gymnasium id of every task's environment (registered by importing :mod:`pomsrl.tasks`)."""

TABLES = ("task", "observation", "reward", "termination", "truncation", "spec", "training")
"""The tables a task file may have, in the order docs/tasks.md describes them."""


class TaskError(PomsrlError):
    """A task file that cannot be used: what is wrong, in which table and key, how to fix it."""


@dataclass(frozen=True)
class RewardTerm:
    """One summand of the reward: ``weight * expression`` of the step's signals."""

    name: str
    expression: str
    weight: float = 1.0


@dataclass(frozen=True)
class Task:
    """A checked task file (see the module docstring and docs/tasks.md).

    :param observation: (signal, scale) pairs: the learner sees ``signal / scale``, clipped.
    :param termination: extra end conditions, name -> expression over the signals; the episode
        ends when one is <= 0, as with the scenario's own ``[termination]``, which applies too.
    :param on_termination: reward added on the step a termination condition ends the episode.
    :param max_steps: truncation after this many steps (None: at the scenario's stop time).
    :param derived: the spec's derived signals, each ``"name = expression"`` (docs/pstl.md).
    :param derived_from: ``"module:function"``, a function of the scenario that returns more
        derived signals (:class:`~pomsrl.monitor.DerivedSignal`), for what an expression cannot say
        (car following's safe distances, compiled from their CasADi derivation); or None.
    :param training_config: the training config ``pomsrl train --task`` starts from, or None.
    """

    name: str
    path: Path
    description: str
    scenario: Path
    observation: tuple[tuple[str, float], ...]
    reward: tuple[RewardTerm, ...]
    on_termination: float
    termination: Mapping[str, str]
    max_steps: int | None
    spec: str
    derived: tuple[str, ...]
    derived_from: str | None
    provided: tuple[DerivedSignal, ...]
    """The signals ``derived_from`` gave for the scenario when the task loaded (called once)."""
    training_config: Path | None

    def load_scenario(self) -> Scenario:
        """The task's scenario, read and checked."""
        return load_scenario(self.scenario)

    def provided_signals(self) -> list[DerivedSignal]:
        """The derived signals ``derived_from`` gives for the task's scenario (none without it)."""
        return list(self.provided)

    @property
    def env_kwarg(self) -> str:
        """How a training config names this task (``[env.kwargs] task``): a shipped task by its
        name, any other by its absolute path (the config is copied into run folders)."""
        return self.name if self.path == shipped_tasks().get(self.name) else str(self.path)

    def required_training_config(self) -> Path:
        """The training config the task names; TaskError saying to give one when it names none."""
        if self.training_config is None:
            raise TaskError(
                f"task {self.name} ({self.path}) names no training config ([training] config); give one with --config"
            )
        return self.training_config

    def env_fields(self, kwargs: Mapping[str, Any]) -> dict[str, Any]:
        """A training config's ``[env]`` id and kwargs (``kwargs`` plus this task) for this task's
        environment; the id imports :mod:`pomsrl.tasks` first, which registers it."""
        return {"id": f"pomsrl.tasks:{TASK_ENV_ID}", "kwargs": {**kwargs, "task": self.env_kwarg}}

    def steps_per_episode(self) -> int:
        """The most steps an episode has: ``max_steps``, else the scenario's stop time in steps."""
        return self.max_steps or self.load_scenario().steps


def shipped_tasks() -> dict[str, Path]:
    """The shipped task files by name."""
    return shipped(SHIPPED_DIR)


def task_file(name_or_path: str | Path) -> Path:
    """A task file path, or the path of a shipped task by name (e.g. ``cartpole``)."""
    return find_file(name_or_path, shipped_tasks(), "task", TaskError)


def load_task(name_or_path: str | Path) -> Task:
    """Read a task file (a path or a shipped name) and check it against its scenario."""
    path = task_file(name_or_path)
    try:
        raw = tomllib.loads(read_text(path, "task file", TaskError))
    except tomllib.TOMLDecodeError as error:
        raise TaskError(f"{path}: malformed TOML: {error}") from None
    try:
        return _task_from_dict(raw, path)
    except TaskError as error:
        raise TaskError(f"{path}: {error}") from None


def _task_from_dict(raw: Mapping[str, Any], path: Path) -> Task:
    check_known_keys(raw, TABLES, "at the top of the task file", TaskError, what="table")
    head = _table(raw, "task")
    check_known_keys(head, ("scenario", "description"), "in [task]", TaskError)
    if not isinstance(head.get("scenario"), str):
        raise TaskError("[task] scenario: expected the name of a shipped scenario or a path, as a string")
    scenario_path = _scenario_path(head["scenario"], path.parent)
    try:
        scenario = load_scenario(scenario_path)
    except ScenarioError as error:
        raise TaskError(f"[task] scenario {head['scenario']!r}: {error}") from None
    signals = tuple(scenario.signals)
    observation = _observation(_table(raw, "observation"), signals)
    reward, on_termination = _reward(_table(raw, "reward"), signals)
    termination = _expressions(_table(raw, "termination", required=False), signals, "[termination] {}")
    max_steps = _max_steps(_table(raw, "truncation", required=False))
    spec_table = _table(raw, "spec")
    check_known_keys(spec_table, ("formula", "derived", "derived_from"), "in [spec]", TaskError)
    formula = spec_table.get("formula")
    if not isinstance(formula, str) or not formula.strip():
        raise TaskError("[spec] formula: expected a pSTL formula as a string (docs/pstl.md)")
    derived = spec_table.get("derived", [])
    if not isinstance(derived, list) or not all(isinstance(item, str) for item in derived):
        raise TaskError('[spec] derived: expected a list of "name = expression" strings')
    derived_from = spec_table.get("derived_from")
    if derived_from is not None and not isinstance(derived_from, str):
        raise TaskError('[spec] derived_from: expected "module:function", as a string')
    provided = _provided_signals(derived_from, scenario)
    training = _table(raw, "training", required=False)
    check_known_keys(training, ("config",), "in [training]", TaskError)
    _check_spec(formula, tuple(derived), provided, signals, scenario.dt)
    return Task(
        name=path.stem,
        path=path,
        description=str(head.get("description", "")),
        scenario=scenario_path,
        observation=observation,
        reward=reward,
        on_termination=on_termination,
        termination=termination,
        max_steps=max_steps,
        spec=formula.strip(),
        derived=tuple(derived),
        derived_from=derived_from,
        provided=tuple(provided),
        training_config=_training_config(training.get("config"), path.parent),
    )


def _table(raw: Mapping[str, Any], name: str, required: bool = True) -> Mapping[str, Any]:
    value = raw.get(name)
    if value is None:
        if required:
            raise TaskError(f"the task file has no [{name}] table (docs/tasks.md lists what each table holds)")
        return {}
    if not isinstance(value, Mapping):
        raise TaskError(f"[{name}] must be a table, got {type(value).__name__}")
    return value


def _scenario_path(name: str, folder: Path) -> Path:
    """A path relative to the task file's folder, or the name of a scenario the engine ships."""
    candidate = (folder / Path(name).expanduser()).resolve()
    if candidate.is_file():
        return candidate
    return find_file(name, shipped_scenarios(), "scenario", TaskError)


def _training_config(name: object, folder: Path) -> Path | None:
    """``[training] config``: a path relative to the task file, or a shipped training config's name."""
    if name is None:
        return None
    if not isinstance(name, str):
        raise TaskError("[training] config: expected a path or the name of a shipped training config, as a string")
    candidate = (folder / Path(name).expanduser()).resolve()
    if candidate.is_file():
        return candidate
    return find_file(name, shipped(TRAINING_CONFIGS_DIR), "training config", TaskError)


def _unknown_signals(names: list[str], signals: tuple[str, ...], where: str) -> None:
    missing = [name for name in names if name not in signals]
    if missing:
        raise TaskError(
            f"{where}: {', '.join(missing)} {'is' if len(missing) == 1 else 'are'} not a signal of the scenario "
            f"(its [signals]: {', '.join(signals)})"
        )


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(float(value)):
        raise TaskError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _observation(table: Mapping[str, Any], signals: tuple[str, ...]) -> tuple[tuple[str, float], ...]:
    if not table:
        raise TaskError("[observation] is empty: name at least one signal and its scale (signal = scale)")
    _unknown_signals(list(table), signals, "[observation]")
    pairs = []
    for name, value in table.items():
        scale = _number(value, f"[observation] {name}")
        if scale <= 0:
            raise TaskError(f"[observation] {name}: the scale must be > 0 (the signal is divided by it), got {scale:g}")
        pairs.append((name, scale))
    return tuple(pairs)


def _reward(table: Mapping[str, Any], signals: tuple[str, ...]) -> tuple[tuple[RewardTerm, ...], float]:
    terms = []
    for name, value in table.items():
        if name == "on_termination":
            continue
        if not isinstance(value, Mapping):
            raise TaskError(
                f'[reward] {name}: a reward term is a table [reward.{name}] with expression = "..." and weight; '
                "the only plain key is on_termination"
            )
        check_known_keys(value, ("expression", "weight"), f"in [reward.{name}]", TaskError)
        expression = value.get("expression")
        if not isinstance(expression, str):
            raise TaskError(f"[reward.{name}] expression: expected an expression of the signals, as a string")
        terms.append(RewardTerm(name, expression, _number(value.get("weight", 1.0), f"[reward.{name}] weight")))
    if not terms:
        raise TaskError('[reward] has no term: add one, e.g. [reward.alive] expression = "1"')
    _expressions({term.name: term.expression for term in terms}, signals, "[reward.{}] expression")
    on_termination = _number(table.get("on_termination", 0.0), "[reward] on_termination")
    return tuple(terms), on_termination


def _expressions(table: Mapping[str, Any], signals: tuple[str, ...], where: str) -> dict[str, str]:
    """Name -> expression text, each parsed over the scenario's signals; ``where`` places a key in
    the errors (``"[termination] {}"``: its ``{}`` is the key's name)."""
    from pomsrl.cosim.expressions import parse_expression

    parsed = {}
    for name, text in table.items():
        place = where.format(name)
        try:
            expression = parse_expression(text, where=place, names=signals, names_instance="signal")
        except ScenarioError as error:
            raise TaskError(str(error)) from None
        strangers = [str(ref) for ref in expression.references if ref.instance != "signal"]
        if strangers:
            raise TaskError(
                f"{place}: {', '.join(strangers)} {'is' if len(strangers) == 1 else 'are'} not a signal of the "
                f"scenario; a task's expressions read its named signals ({', '.join(signals)}) by bare name"
            )
        parsed[name] = expression.text
    return parsed


def _max_steps(table: Mapping[str, Any]) -> int | None:
    check_known_keys(table, ("max_steps",), "in [truncation]", TaskError)
    value = table.get("max_steps")
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise TaskError(f"[truncation] max_steps: expected a whole number of steps >= 1, got {value!r}")
    return value


def _check_spec(
    formula: str, derived: tuple[str, ...], provided: list[DerivedSignal], signals: tuple[str, ...], dt: float
) -> None:
    """The spec parses and reads only signals the scenario has or the task derives."""
    from pomsrl.monitor import SpecError, expression_signal, parse

    try:
        parsed = parse(formula)
        made = [expression_signal(text) for text in derived]
    except SpecError as error:
        raise TaskError(f"[spec]: {error}") from None
    names = {signal.name for signal in made} | {signal.name for signal in provided}
    needed = sorted(set(parsed.signals) - names)
    _unknown_signals(needed, signals, "[spec] formula")
    for signal in made:
        _unknown_signals(list(signal.inputs), signals, f"[spec] derived {signal.name}")
    for given in provided:
        _unknown_signals(list(given.inputs), signals, f"[spec] derived_from's {given.name}")
    parsed.horizon(dt)  # a 'prev' with no step would fail here, not at the first reset


def _provided_signals(reference: str | None, scenario: Scenario) -> list[DerivedSignal]:
    """Call ``"module:function"`` on the scenario; a TaskError says what failed (import, name, result)."""
    import importlib

    from pomsrl.monitor import DerivedSignal

    if reference is None:
        return []
    where = f"[spec] derived_from {reference!r}"
    module_name, _, function_name = reference.partition(":")
    if not module_name or not function_name:
        raise TaskError(f'{where}: expected "module:function", e.g. "pomsrl.carfollowing.safety:safe_distances"')
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise TaskError(f"{where}: cannot import {module_name}: {error}") from None
    function = getattr(module, function_name, None)
    if not callable(function):
        raise TaskError(f"{where}: {module_name} has no function {function_name}")
    try:
        signals = function(scenario)
    except PomsrlError as error:  # e.g. a limit the scenario does not state
        raise TaskError(f"{where}: {error}") from None
    if not isinstance(signals, list | tuple):
        raise TaskError(f"{where}: expected a list of pomsrl.monitor.DerivedSignal, got {type(signals).__name__}")
    wrong = [type(signal).__name__ for signal in signals if not isinstance(signal, DerivedSignal)]
    if wrong:
        raise TaskError(f"{where}: expected a list of pomsrl.monitor.DerivedSignal, it holds {', '.join(wrong)}")
    return list(signals)
