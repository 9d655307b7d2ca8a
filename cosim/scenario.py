"""The system description: which FMUs run, how they are wired, and what the monitor sees.

A scenario is a TOML file (see ``pomsrl/carfollowing/scenarios/car_following.toml`` and
``docs/scenarios.md``)::

    [simulation]      dt, stop_time, order = "gauss-seidel" | "jacobi"
    [instances.NAME]  fmu = "path.fmu" or "pomsrl:Vehicle.fmu", parameters = {...},
                      solver = "cvode" | "euler" (Model Exchange), step, tolerance, max_step
    connections       ["ego.x -> rear.x_lead", {from = "...", to = "...", gain = ..., ...}]
    [actions.NAME]    range = [low, high], unit = "m/s2", to = "ego.a_cmd" (or a list of
                      targets, each with an adapter or an expression of the action)
    [signals]         NAME = "expression over instance.variable"
    [termination]     NAME = "expression": the episode ends when it is <= 0
    [randomize]       "instance.parameter" = [low, high] or "seed"

Everything the master needs from a third-party FMU (its path, variable names, unit adapters)
lives here, so swapping a vehicle model never means editing code. Loading validates the
structure and the expressions; checking names against the FMUs happens when the master opens
them (:mod:`cosim.master`).
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pomsrl.cosim.errors import ScenarioError
from pomsrl.cosim.expressions import Expression, VariableRef, parse_expression
from pomsrl.cosim.ssp import read_ssp_table
from pomsrl.errors import check_known_keys
from pomsrl.paths import read_text, resolve_fmu_location

StartValue = float | int | bool

UNIT_CONVERSIONS: Mapping[str, tuple[float, float]] = {
    "km/h -> m/s": (1 / 3.6, 0.0),
    "m/s -> km/h": (3.6, 0.0),
    "mph -> m/s": (0.44704, 0.0),
    "m/s -> mph": (1 / 0.44704, 0.0),
    "deg -> rad": (math.pi / 180, 0.0),
    "rad -> deg": (180 / math.pi, 0.0),
    "g -> m/s2": (9.80665, 0.0),
    "m/s2 -> g": (1 / 9.80665, 0.0),
    "mm -> m": (1e-3, 0.0),
    "m -> mm": (1e3, 0.0),
}
"""Unit conversions an adapter may name: value_out = gain * value_in + offset."""

_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

ORDERS = ("gauss-seidel", "jacobi")
"""Step orders of the master (:mod:`pomsrl.cosim.master`): Gauss-Seidel feeds each instance the
outputs of those stepped before it in the same step; Jacobi feeds every instance the outputs at
the start of the step, as libcosim and most parallel masters do."""

ACTION_INSTANCE = "action"
"""Pseudo-instance of the actions in the master's value buffer (``action.acceleration``); no FMU
instance may take this name."""


@dataclass(frozen=True)
class Adapter:
    """An affine map with optional clamping applied to a value on its way to an FMU input.

    ``convert`` (a key of :data:`UNIT_CONVERSIONS`) runs first, then ``gain``/``offset``,
    then the clamp to ``[low, high]``.
    """

    gain: float = 1.0
    offset: float = 0.0
    low: float = -math.inf
    high: float = math.inf

    def wrap(self, source: str) -> str:
        """Python source applying this adapter to the value computed by ``source``."""
        if self.gain != 1.0 or self.offset != 0.0:
            source = f"({self.gain!r} * {source} + {self.offset!r})"
        if math.isfinite(self.low) and math.isfinite(self.high):
            source = f"clamp({source}, {self.low!r}, {self.high!r})"
        elif math.isfinite(self.high):
            source = f"min({source}, {self.high!r})"
        elif math.isfinite(self.low):
            source = f"max({source}, {self.low!r})"
        return source


@dataclass(frozen=True)
class Connection:
    """``source`` (an expression over FMU variables) feeds the input ``target`` each step."""

    source: Expression
    target: VariableRef
    adapter: Adapter = Adapter()


@dataclass(frozen=True)
class ActionTarget:
    """One FMU input an action drives: the action's value, or ``expression`` of it, then the adapter.

    ``expression`` maps the action non-linearly onto one input (an asymmetric throttle/brake
    pedal: ``max(acceleration, 0) / 3 + min(acceleration, 0) / 8``); bare names in it are the
    scenario's actions, ``instance.variable`` its FMU variables.
    """

    target: VariableRef
    adapter: Adapter = Adapter()
    expression: Expression | None = None


@dataclass(frozen=True)
class Action:
    """A control channel: the agent's value in [-1, 1] maps onto ``[low, high]``.

    The map is linear, or, with ``center`` given, piecewise linear through it: [-1, 0] onto
    [low, center] and [0, 1] onto [center, high], so that the normalised 0 is the physical
    ``center`` (an acceleration range [-8, 3] with center 0 makes 0 "keep the speed", where the
    linear map would brake at -2.5 m/s2).
    """

    name: str
    low: float
    high: float
    targets: tuple[ActionTarget, ...]
    center: float | None = None
    unit: str | None = None
    """What the physical value is measured in (``m/s2``, ``rad``, ``1`` for a fraction): a
    controller that writes this action checks it (a throttle fraction is no acceleration)."""
    quantity: str | None = None
    """What the value is (``acceleration``, ``steering angle``, ``throttle``), for people and checks."""

    @property
    def middle(self) -> float:
        """The physical value of the normalised 0."""
        return 0.5 * (self.low + self.high) if self.center is None else self.center

    def scale(self, normalised: float) -> float:
        """Map a normalised action in [-1, 1] to physical units."""
        middle = self.middle
        return middle + normalised * ((self.high - middle) if normalised >= 0.0 else (middle - self.low))

    def normalise(self, physical: float) -> float:
        """The normalised action in [-1, 1] whose :meth:`scale` is ``physical`` (clipped to the range)."""
        middle = self.middle
        if physical >= middle:
            return min(1.0, (physical - middle) / (self.high - middle))
        return max(-1.0, (physical - middle) / (middle - self.low))


SOLVERS = ("cvode", "euler")
"""Solvers the master integrates a Model Exchange FMU with (fmpy's CVodeSolver and ForwardEuler)."""
SOLVER_KEYS = {"solver", "step", "tolerance", "max_step"}
SOLVER_OPTIONS = {"euler": ("step",), "cvode": ("tolerance", "max_step")}
"""The options each solver takes (keys of ``[instances.NAME]``, fields of :class:`SolverOptions`)."""
DEFAULT_TOLERANCE = 1e-6


@dataclass(frozen=True)
class SolverOptions:
    """How the master integrates a Model Exchange instance over each communication step.

    :param method: ``"cvode"`` (variable step, :class:`fmpy.sundials.CVodeSolver`) or ``"euler"``
        (fixed step, :class:`fmpy.simulation.ForwardEuler`).
    :param step: Euler's step; the communication step dt must be a whole number of them
        (default: dt, one Euler step per communication step).
    :param tolerance: CVode's relative tolerance (its absolute tolerance is this times each
        state's nominal value).
    :param max_step: CVode's largest internal step (default: dt).
    """

    method: str
    step: float | None = None
    tolerance: float = DEFAULT_TOLERANCE
    max_step: float | None = None


@dataclass(frozen=True)
class Instance:
    """One FMU instance: its file, the start values applied at every reset, and for a Model
    Exchange FMU the solver the master integrates it with (None: Co-Simulation)."""

    name: str
    fmu: Path
    parameters: Mapping[str, StartValue] = field(default_factory=dict)
    solver: SolverOptions | None = None


@dataclass(frozen=True)
class Randomization:
    """How one start value is drawn per episode: uniform in [low, high], or a fresh seed."""

    target: VariableRef
    low: float = 0.0
    high: float = 0.0
    is_seed: bool = False


@dataclass(frozen=True)
class Scenario:
    """A validated system description (see the module docstring for the file format)."""

    name: str
    path: Path | None
    dt: float
    stop_time: float
    instances: Mapping[str, Instance]
    connections: tuple[Connection, ...]
    actions: Mapping[str, Action]
    signals: Mapping[str, Expression]
    termination: Mapping[str, Expression]
    randomize: tuple[Randomization, ...]
    raw: Mapping[str, Any] = field(repr=False, default_factory=dict)
    order: str = "gauss-seidel"
    """How one step feeds the instances their inputs (:data:`ORDERS`)."""

    @property
    def steps(self) -> int:
        """Number of communication steps in a full episode."""
        return int(round(self.stop_time / self.dt))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file, or an SSP 1.0 system (``.ssp``, :mod:`pomsrl.cosim.ssp`)."""
    path = Path(path)
    if path.suffix.lower() == ".ssp":
        raw, folder = read_ssp_table(path)
        return scenario_from_dict(raw, base_dir=folder, name=path.stem, path=path)
    text = read_text(path, "scenario file", ScenarioError)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{path}: malformed TOML: {error}") from None
    return scenario_from_dict(raw, base_dir=path.parent, name=path.stem, path=path)


def scenario_from_dict(
    raw: Mapping[str, Any], *, base_dir: Path, name: str = "scenario", path: Path | None = None
) -> Scenario:
    """Validate a parsed scenario; relative FMU paths resolve against ``base_dir``."""
    where = str(path) if path else name
    _check_keys(
        raw, {"simulation", "instances", "connections", "actions", "signals", "termination", "randomize"}, where
    )
    simulation = _table(raw, "simulation", where, required=True)
    _check_keys(simulation, {"dt", "stop_time", "order"}, f"{where} [simulation]")
    dt = _positive(simulation, "dt", f"{where} [simulation]", default=0.1)
    stop_time = _positive(simulation, "stop_time", f"{where} [simulation]", default=30.0)
    _check_steps(dt, stop_time, f"{where} [simulation]")
    order = simulation.get("order", "gauss-seidel")
    if order not in ORDERS:
        raise ScenarioError(
            f"{where} [simulation]: order {order!r} is not a step order; choose one of "
            f"{', '.join(repr(o) for o in ORDERS)} (docs/scenarios.md, 'Step order')"
        )

    instances = _instances(_table(raw, "instances", where, required=True), base_dir, where, dt)
    scenario = Scenario(
        name=name,
        path=path,
        dt=dt,
        stop_time=stop_time,
        instances=instances,
        connections=tuple(_connections(raw.get("connections", []), where)),
        actions=_actions(_table(raw, "actions", where), where),
        signals=_expressions(_table(raw, "signals", where), f"{where} [signals]"),
        termination=_expressions(_table(raw, "termination", where), f"{where} [termination]"),
        randomize=tuple(_randomizations(_table(raw, "randomize", where), where)),
        raw=raw,
        order=order,
    )
    _check_instance_names(scenario, where)
    _check_inputs_driven_once(scenario, where)
    return scenario


def _check_keys(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    check_known_keys(table, sorted(allowed), f"in {where}", ScenarioError)


def _table(raw: Mapping[str, Any], key: str, where: str, *, required: bool = False) -> dict:
    value = raw.get(key)
    if value is None:
        if required:
            raise ScenarioError(f"{where}: missing the [{key}] table")
        return {}
    if not isinstance(value, dict):
        raise ScenarioError(f"{where}: [{key}] must be a table, got {type(value).__name__}")
    return value


def _positive(table: Mapping[str, Any], key: str, where: str, *, default: float) -> float:
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (value > 0 and math.isfinite(value)):
        raise ScenarioError(f"{where}: {key} must be a positive, finite number of seconds, got {value!r}")
    return float(value)


MAX_STEPS = 10**8
"""Most communication steps of one episode (10^8 steps at ~20 us: over half an hour)."""


def _check_steps(dt: float, stop_time: float, where: str) -> None:
    """An episode is a whole number (>= 1, <= MAX_STEPS) of steps dt: nothing is cut or never run."""
    ratio = stop_time / dt
    if not math.isfinite(ratio) or ratio > MAX_STEPS:
        raise ScenarioError(
            f"{where}: stop_time {stop_time:g} s / dt {dt:g} s = {ratio:g} steps, more than {MAX_STEPS:g}; "
            "use a larger dt or a shorter stop_time"
        )
    steps = round(ratio)
    if steps < 1:
        raise ScenarioError(
            f"{where}: stop_time {stop_time:g} s is shorter than one step dt = {dt:g} s: the episode would have no step"
        )
    if abs(steps * dt - stop_time) > 1e-9 * max(1.0, stop_time):
        raise ScenarioError(
            f"{where}: stop_time {stop_time:g} s is not a multiple of dt = {dt:g} s (the last "
            f"{stop_time - int(ratio) * dt:g} s would be cut); use e.g. stop_time = {steps * dt:g}"
        )


def _solver(spec: Mapping[str, Any], dt: float, where: str) -> SolverOptions | None:
    """The Model Exchange solver options of one instance, or None when it names no solver."""
    given = SOLVER_KEYS & set(spec)
    if not given:
        return None
    method = spec.get("solver")
    if method not in SOLVERS:
        raise ScenarioError(
            f"{where}: solver {method!r} is not one of {', '.join(repr(s) for s in SOLVERS)}"
            + (f" ({', '.join(sorted(given))} given without solver)" if method is None else "")
        )
    own = set(SOLVER_OPTIONS[method])
    foreign = sorted(given - own - {"solver"})
    if foreign:
        raise ScenarioError(
            f"{where}: {', '.join(foreign)} do(es) not apply to solver {method!r}; it takes {', '.join(sorted(own))}"
        )
    numbers = {key: _positive(spec, key, where, default=1.0) for key in given & {"step", "max_step"}}
    tolerance = spec.get("tolerance", DEFAULT_TOLERANCE)
    if isinstance(tolerance, bool) or not isinstance(tolerance, int | float) or not 0.0 < tolerance < 1.0:
        raise ScenarioError(f"{where}: tolerance must be a relative tolerance in (0, 1), got {tolerance!r}")
    step = numbers.get("step")
    if step is not None:
        ratio = dt / step
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise ScenarioError(
                f"{where}: Euler step {step:g} s must divide the communication step dt = {dt:g} s into a whole "
                f"number of steps (e.g. step = {dt / max(1, round(ratio)):g})"
            )
    return SolverOptions(method, step, float(tolerance), numbers.get("max_step"))


def _instances(table: Mapping[str, Any], base_dir: Path, where: str, dt: float) -> dict[str, Instance]:
    instances = {}
    for name, spec in table.items():
        at = f"{where} [instances.{name}]"
        if not _IDENTIFIER.match(name):
            raise ScenarioError(f"{at}: instance names must be identifiers (letters, digits, _)")
        if name == ACTION_INSTANCE:
            raise ScenarioError(f"{at}: {ACTION_INSTANCE!r} is reserved for the actions; rename the instance")
        if not isinstance(spec, dict):
            raise ScenarioError(f"{at}: must be a table with an 'fmu' path")
        _check_keys(spec, {"fmu", "parameters"} | SOLVER_KEYS, at)
        if not isinstance(spec.get("fmu"), str):
            raise ScenarioError(
                f"{at}: missing 'fmu' (path to the .fmu file, relative to the scenario, "
                "or pomsrl:NAME.fmu for one of pomsrl's own FMUs)"
            )
        parameters = spec.get("parameters", {})
        if not isinstance(parameters, dict) or not all(isinstance(v, (int, float, bool)) for v in parameters.values()):
            raise ScenarioError(f"{at}: 'parameters' must map variable names to numbers or booleans")
        try:
            location = resolve_fmu_location(spec["fmu"], base_dir)
        except ValueError as error:
            raise ScenarioError(f"{at}: fmu {error}") from None
        instances[name] = Instance(name, location, dict(parameters), _solver(spec, dt, at))
    if not instances:
        raise ScenarioError(f"{where}: [instances] is empty; declare at least one FMU")
    return instances


def _adapter(spec: Mapping[str, Any], where: str) -> Adapter:
    gain, offset = 1.0, 0.0
    if "convert" in spec:
        if spec["convert"] not in UNIT_CONVERSIONS:
            raise ScenarioError(
                f"{where}: unknown unit conversion {spec['convert']!r}; known: {', '.join(UNIT_CONVERSIONS)}"
            )
        gain, offset = UNIT_CONVERSIONS[spec["convert"]]
    gain *= float(spec.get("gain", 1.0))
    offset = offset * float(spec.get("gain", 1.0)) + float(spec.get("offset", 0.0))
    low, high = -math.inf, math.inf
    if "clamp" in spec:
        clamp = spec["clamp"]
        if not (isinstance(clamp, list) and len(clamp) == 2 and float(clamp[0]) <= float(clamp[1])):
            raise ScenarioError(f"{where}: clamp must be [low, high] with low <= high, got {clamp!r}")
        low, high = float(clamp[0]), float(clamp[1])
    return Adapter(gain, offset, low, high)


def _target(text: Any, where: str) -> VariableRef:
    expression = parse_expression(text, where=where)
    reference = expression.single_reference
    if reference is None:
        raise ScenarioError(f"{where}: the target {text!r} must be one instance.input, not an expression")
    return reference


_ADAPTER_KEYS = {"gain", "offset", "clamp", "convert"}


def _connections(entries: Any, where: str) -> list[Connection]:
    if not isinstance(entries, list):
        raise ScenarioError(f"{where}: 'connections' must be a list")
    connections = []
    for index, entry in enumerate(entries):
        at = f"{where} connections[{index}]"
        if isinstance(entry, str):
            if entry.count("->") != 1:
                raise ScenarioError(f"{at}: write a connection as 'source -> instance.input', got {entry!r}")
            source, target_text = (part.strip() for part in entry.split("->"))
            connections.append(Connection(parse_expression(source, where=at), _target(target_text, at)))
        elif isinstance(entry, dict):
            _check_keys(entry, {"from", "to"} | _ADAPTER_KEYS, at)
            if "from" not in entry or "to" not in entry:
                raise ScenarioError(f"{at}: a connection table needs 'from' and 'to'")
            connections.append(
                Connection(
                    parse_expression(entry["from"], where=at),
                    _target(entry["to"], at),
                    _adapter(entry, at),
                )
            )
        else:
            raise ScenarioError(f"{at}: expected a string or a table, got {entry!r}")
    return connections


def _actions(table: Mapping[str, Any], where: str) -> dict[str, Action]:
    actions = {}
    for name, spec in table.items():
        at = f"{where} [actions.{name}]"
        if not _IDENTIFIER.match(name):
            raise ScenarioError(f"{at}: action names must be identifiers (letters, digits, _)")
        if not isinstance(spec, dict):
            raise ScenarioError(f"{at}: must be a table with 'range' and 'to'")
        _check_keys(spec, {"range", "to", "center", "unit", "quantity"}, at)
        bounds = spec.get("range")
        if not (
            isinstance(bounds, list)
            and len(bounds) == 2
            and all(isinstance(b, int | float) and not isinstance(b, bool) for b in bounds)
            and float(bounds[0]) < float(bounds[1])
        ):
            raise ScenarioError(f"{at}: range must be [low, high] with low < high, got {bounds!r}")
        center = spec.get("center")
        if center is not None and not (
            isinstance(center, int | float) and not isinstance(center, bool) and bounds[0] < center < bounds[1]
        ):
            raise ScenarioError(f"{at}: center must be a number strictly inside the range {bounds!r}, got {center!r}")
        for key in ("unit", "quantity"):
            if key in spec and not (isinstance(spec[key], str) and spec[key].strip()):
                raise ScenarioError(f"{at}: {key} must be a non-empty string, got {spec[key]!r}")
        targets_spec = spec.get("to")
        if isinstance(targets_spec, (str, dict)):
            targets_spec = [targets_spec]
        if not isinstance(targets_spec, list) or not targets_spec:
            raise ScenarioError(f"{at}: 'to' must name at least one instance.input")
        targets = [_action_target(item, f"{at} to[{index}]", table) for index, item in enumerate(targets_spec)]
        actions[name] = Action(
            name,
            float(bounds[0]),
            float(bounds[1]),
            tuple(targets),
            None if center is None else float(center),
            spec.get("unit"),
            spec.get("quantity"),
        )
    return actions


def _action_target(item: Any, where: str, actions: Mapping[str, Any]) -> ActionTarget:
    """``"instance.input"``, or a table with ``var`` and an adapter and/or an ``expression``."""
    if isinstance(item, str):
        return ActionTarget(_target(item, where))
    if not isinstance(item, dict):
        raise ScenarioError(f"{where}: expected 'instance.input' or a table with 'var'")
    _check_keys(item, {"var", "expression"} | _ADAPTER_KEYS, where)
    expression = None
    if "expression" in item:
        expression = parse_expression(
            item["expression"], where=f"{where} expression", names=set(actions), names_instance=ACTION_INSTANCE
        )
    return ActionTarget(_target(item.get("var"), where), _adapter(item, where), expression)


def _expressions(table: Mapping[str, Any], where: str) -> dict[str, Expression]:
    expressions = {}
    for name, text in table.items():
        if not _IDENTIFIER.match(name):
            raise ScenarioError(f"{where}: {name!r} is not a valid name (letters, digits, _)")
        expressions[name] = parse_expression(text, where=f"{where} {name}")
    return expressions


def _randomizations(table: Mapping[str, Any], where: str) -> list[Randomization]:
    result = []
    for key, spec in table.items():
        at = f"{where} [randomize] {key!r}"
        target = _target(key, at)
        if spec == "seed":
            result.append(Randomization(target, is_seed=True))
        elif isinstance(spec, list) and len(spec) == 2 and float(spec[0]) <= float(spec[1]):
            result.append(Randomization(target, float(spec[0]), float(spec[1])))
        else:
            raise ScenarioError(f'{at}: expected [low, high] or "seed", got {spec!r}')
    return result


def _check_instance_names(scenario: Scenario, where: str) -> None:
    """Every reference must name a declared instance (variables are checked against the FMUs)."""
    names = list(scenario.instances)
    references: list[tuple[VariableRef, str]] = []
    for connection in scenario.connections:
        references += [(r, "connections") for r in connection.source.references]
        references.append((connection.target, "connections"))
    for action in scenario.actions.values():
        for target in action.targets:
            references.append((target.target, f"[actions.{action.name}]"))
            if target.expression is not None:
                references += [
                    (r, f"[actions.{action.name}]")
                    for r in target.expression.references
                    if r.instance != ACTION_INSTANCE
                ]
    for section, table in (("[signals]", scenario.signals), ("[termination]", scenario.termination)):
        for expression in table.values():
            references += [(r, section) for r in expression.references]
    references += [(r.target, "[randomize]") for r in scenario.randomize]
    for reference, section in references:
        if reference.instance not in scenario.instances:
            close = difflib.get_close_matches(reference.instance, names, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else f"; instances: {', '.join(names)}"
            raise ScenarioError(f"{where} {section}: {reference} names unknown instance {reference.instance!r}{hint}")


def _check_inputs_driven_once(scenario: Scenario, where: str) -> None:
    """An input takes one value per step: refuse two drivers, naming both and how to merge them."""
    drivers: dict[VariableRef, list[tuple[str | None, str]]] = {}  # input -> (action name or None, label)
    for index, connection in enumerate(scenario.connections):
        drivers.setdefault(connection.target, []).append((None, f"connections[{index}] ({connection.source.text})"))
    for action in scenario.actions.values():
        for index, target in enumerate(action.targets):
            drivers.setdefault(target.target, []).append((action.name, f"action {action.name!r} to[{index}]"))
    for driven, sources in drivers.items():
        if len(sources) < 2:
            continue
        owners = {owner for owner, _ in sources}
        labels = " and ".join(label for _, label in sources)
        if len(owners) == 1 and None not in owners:
            owner = sources[0][0]
            hint = (
                "an input takes one value: map the action onto it with one target and an expression, e.g. "
                f'{{ var = "{driven}", expression = "max({owner}, 0) / 3 + min({owner}, 0) / 8" }}'
            )
        else:
            hint = "an input takes one value per step: drive it from one place (combine the sources in one expression)"
        raise ScenarioError(f"{where}: input {driven} is driven {len(sources)} times, by {labels}; {hint}")


def action_target_expressions(scenario: Scenario) -> list[Expression]:
    """The expressions of the scenario's action targets (they may read FMU variables too)."""
    return [t.expression for a in scenario.actions.values() for t in a.targets if t.expression is not None]


def referenced_variables(scenario: Scenario) -> dict[str, list[str]]:
    """Variables each instance must provide to others (read each step), in first-use order."""
    read: dict[str, list[str]] = {name: [] for name in scenario.instances}
    expressions: Sequence[Expression] = [
        *(c.source for c in scenario.connections),
        *action_target_expressions(scenario),
        *scenario.signals.values(),
        *scenario.termination.values(),
    ]
    for expression in expressions:
        for reference in expression.references:
            if reference.instance == ACTION_INSTANCE:
                continue
            if reference.variable not in read[reference.instance]:
                read[reference.instance].append(reference.variable)
    return read
