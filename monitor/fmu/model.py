"""The monitor as a model folder of pomsrl's FMU framework: ``model.toml`` + ``model.c``.

Why here and not in ``pomsrl.fmus``: only the monitor knows its lowered program, its kernel
and its NaN policy, while the FMU framework knows nothing of pSTL (engines do not import each
other). This module writes what any model folder holds, the variables in ``model.toml`` and
the equations in ``model.c`` (which includes a copy of the monitor's ``kernel.c``), so the
FMU builder compiles it like any other model; ``pomsrl spec export-fmu`` joins the two.

Variables, in value-reference order: one Real input per measured signal (sorted), the fixed
parameters (``inputs_at_step_end``, then those of the C-derived signals), the outputs
``rho`` (Real), ``sat`` (Boolean) and, with ``outputs="all"``, ``rho_<k>`` per subformula.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import tomli_w

from pomsrl import __version__
from pomsrl.monitor import kernel
from pomsrl.monitor import syntax as s
from pomsrl.monitor.derived import DerivedSignal, ExpressionSignal
from pomsrl.monitor.errors import ExportError
from pomsrl.monitor.fmu import csource
from pomsrl.monitor.fmu.names import check_model_identifier, check_name
from pomsrl.monitor.fmu.signals import CParameter, CSignal
from pomsrl.monitor.formula import check_dt, check_intervals, parse
from pomsrl.monitor.printer import to_text
from pomsrl.monitor.program import Program, lower
from pomsrl.monitor.resolve import Resolved, resolve

OUTPUT_CHOICES = ("rho", "all")
UNITS: dict[str, dict[str, float]] = {
    "m": {"m": 1},
    "s": {"s": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "km/h": {"m": 1, "s": -1, "factor": 1 / 3.6},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "deg": {"rad": 1, "factor": math.pi / 180},
    "kg": {"kg": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "K": {"K": 1},
    "1": {"factor": 1.0},
}
"""Units with known SI exponents; any other unit is declared without a BaseUnit (FMI allows it)."""


@dataclass(frozen=True)
class MonitorFmuConfig:
    """What the monitor FMU computes and how it describes itself.

    :param formula: the pSTL spec text.
    :param dt: the sampling step in seconds, which is the FMU's communication step.
    :param name: the modelIdentifier (and the FMU's file name).
    :param derived: derived signals the spec may read: :class:`ExpressionSignal` (inlined into
        the kernel's program) or :class:`CSignal` (compiled C, e.g. CasADi's); Python
        :class:`DerivedSignal` functions cannot run inside an FMU and are refused.
    :param units: signal name -> unit of its input.
    :param outputs: ``"rho"`` (``rho`` and ``sat``) or ``"all"`` (also ``rho_<k>`` per subformula).
    :param max_multiple: ``doStep`` accepts ``h = k*dt`` for ``1 <= k <= max_multiple``, taking k
        samples with the inputs held; any other step is an error.
    :param stop_time: the DefaultExperiment's stop time.
    """

    formula: str
    dt: float
    name: str = "Monitor"
    derived: Sequence[ExpressionSignal | CSignal] = ()
    units: Mapping[str, str] = field(default_factory=dict)
    outputs: str = "rho"
    max_multiple: int = 1
    stop_time: float = 10.0


@dataclass(frozen=True)
class MonitorModel:
    """A written model folder and what its FMU will hold (for messages and tests)."""

    folder: Path
    name: str
    formula: str
    canonical: str
    horizon: float
    horizon_steps: int | None
    inputs: tuple[tuple[str, str | None], ...]
    parameters: tuple[CParameter, ...]
    outputs: tuple[tuple[str, str], ...]
    """(name, description): the description of ``rho_<k>`` is its subformula's text."""


def _check_config(config: MonitorFmuConfig) -> float:
    check_model_identifier(config.name)
    dt = check_dt(config.dt)
    if config.outputs not in OUTPUT_CHOICES:
        raise ExportError(f"outputs must be one of {', '.join(OUTPUT_CHOICES)}, got {config.outputs!r}")
    if isinstance(config.max_multiple, bool) or not isinstance(config.max_multiple, int) or config.max_multiple < 1:
        raise ExportError(f"max_multiple must be an integer >= 1 (1: only h = dt), got {config.max_multiple!r}")
    if not (math.isfinite(config.stop_time) and config.stop_time > 0):
        raise ExportError(f"stop_time must be a positive number of seconds, got {config.stop_time!r}")
    for item in config.derived:
        if isinstance(item, DerivedSignal):
            raise ExportError(
                f"derived signal {item.name!r} is a Python function, which cannot run inside an FMU: "
                f"give it as an expression ('{item.name} = ...') or as generated C (a CSignal, e.g. from CasADi)"
            )
        if not isinstance(item, (ExpressionSignal, CSignal)):
            raise ExportError(f"derived signals must be ExpressionSignal or CSignal, got {type(item).__name__}")
    return dt


def _placeholder(signal: CSignal) -> DerivedSignal:
    """A stand-in so that :func:`resolve` orders C signals like any opaque derived signal."""

    def refuse(*_: object) -> float:
        raise ExportError(f"{signal.name} is evaluated inside the FMU only")

    return DerivedSignal(signal.name, signal.inputs, refuse, signal.description)


def _parameters(signals: Sequence[CSignal]) -> tuple[CParameter, ...]:
    found: dict[str, CParameter] = {}
    for signal in signals:
        for parameter in signal.parameters:
            known = found.setdefault(parameter.name, parameter)
            if known != parameter:
                raise ExportError(
                    f"parameter {parameter.name!r} is declared twice with different values or rules "
                    f"({known} and {parameter}); give the C signals one definition"
                )
    return tuple(found.values())


def write_model(config: MonitorFmuConfig, parent: Path) -> MonitorModel:
    """Write ``parent/<name>/`` (model.toml, model.c, kernel.c) for the FMU builder.

    Raises :class:`~pomsrl.monitor.errors.SpecError` (with a caret) for a bad formula and
    :class:`~pomsrl.monitor.errors.ExportError` for names, units and options it cannot export.
    """
    dt = _check_config(config)
    formula = parse(config.formula)
    check_intervals(formula, dt)
    expressions = [d for d in config.derived if isinstance(d, ExpressionSignal)]
    c_signals = {d.name: d for d in config.derived if isinstance(d, CSignal)}
    resolved = resolve(formula, [*expressions, *(_placeholder(c) for c in c_signals.values())])
    program = lower(resolved.formula, dt)
    functions: list[CSignal | ExpressionSignal] = []  # C signals and expressions they read, inputs first
    for function in resolved.functions:
        if function.name in c_signals:
            functions.append(c_signals[function.name])
        else:  # an expression signal on a C signal's inputs: printed as C
            functions.append(next(e for e in expressions if e.name == function.name))
    used_c = [f for f in functions if isinstance(f, CSignal)]
    parameters = _parameters(used_c)

    measured = resolved.measured
    unknown_units = sorted(set(config.units) - set(measured))
    if unknown_units:
        raise ExportError(
            f"--unit names {', '.join(map(repr, unknown_units))}, which the spec does not read as an input; "
            f"its inputs are {', '.join(measured) or 'none'}"
        )
    outputs = [("rho", f"robustness of {formula}"), ("sat", "the spec is satisfied: rho >= 0")]
    subformulas = []
    if config.outputs == "all":
        for k, node in enumerate(n for n in formula.subformulas() if n != formula.root):
            outputs.append((f"rho_{k + 1}", f"robustness of {to_text(node)}"))
            subformulas.append((f"rho_{k + 1}", program.slots[resolved.nodes[node]]))
    names: dict[str, str] = {}
    for what, name in [  # the FMU's own names first, so a clash names the user's signal
        *(("output", n) for n, _ in outputs),
        ("parameter", "inputs_at_step_end"),
        *(("parameter", p.name) for p in parameters),
        *(("signal", n) for n in measured),
    ]:
        check_name(name, what)
        if name in names:
            raise ExportError(f"{what} {name!r} clashes with the FMU's {names[name]} {name!r}; rename the {what}")
        names[name] = what
    for name, unit in config.units.items():
        if not isinstance(unit, str) or not unit.strip() or any(ord(c) < 32 for c in unit):
            raise ExportError(f"unit {unit!r} of {name!r} must be a non-empty printable string, e.g. m/s")

    horizon = formula.horizon(dt)
    steps = formula.horizon_steps(dt) if math.isfinite(horizon) else None
    folder = Path(parent) / config.name
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    shutil.copyfile(kernel.SOURCES[1], folder / "kernel.c")
    toml = _model_toml(config, formula.text, str(formula), horizon, steps, measured, parameters, outputs, program)
    (folder / "model.toml").write_text(toml, encoding="utf-8")
    source = csource.model_source(
        csource.ModelCode(
            formula=formula.text,
            program=program,
            dt=dt,
            max_multiple=config.max_multiple,
            measured=measured,
            functions=tuple(functions),
            parameters=parameters,
            subformulas=tuple(subformulas),
            atoms=_atom_texts(resolved, program.atoms),
        )
    )
    (folder / "model.c").write_text(source, encoding="utf-8")
    return MonitorModel(
        folder=folder,
        name=config.name,
        formula=formula.text,
        canonical=str(formula),
        horizon=horizon,
        horizon_steps=steps,
        inputs=tuple((n, config.units.get(n)) for n in measured),
        parameters=parameters,
        outputs=tuple(outputs),
    )


def _atom_texts(resolved: Resolved, atoms: Sequence[s.Compare]) -> tuple[str, ...]:
    """Each checked atom as the user wrote it (before derived signals were inlined)."""
    original = {node: before for before, node in resolved.nodes.items()}
    return tuple(to_text(original.get(atom, atom)) for atom in atoms)


def _model_toml(
    config: MonitorFmuConfig,
    text: str,
    canonical: str,
    horizon: float,
    steps: int | None,
    measured: Sequence[str],
    parameters: Sequence[CParameter],
    outputs: Sequence[tuple[str, str]],
    program: Program,
) -> str:
    units = {*(config.units.values()), *(p.unit for p in parameters if p.unit)}
    variables: list[dict[str, object]] = []
    for name in measured:
        entry: dict[str, object] = {
            "name": name,
            "causality": "input",
            "type": "Real",
            "start": 0.0,
            "description": f"signal {name} of the spec, sampled every {config.dt:g} s",
        }
        if name in config.units:
            entry["unit"] = config.units[name]
        variables.append(entry)
    variables.append(
        {
            "name": "inputs_at_step_end",
            "causality": "parameter",
            "type": "Boolean",
            "start": False,
            "description": "false (FMI): inputs set before doStep(t, h) are the sample at t, outputs lag one step; "
            "true: they are the sample at t + h (a master stepping this FMU after its sources) and the inputs "
            "at initialisation are the first sample",
        }
    )
    for parameter in parameters:
        entry = {
            "name": parameter.name,
            "causality": "parameter",
            "type": "Real",
            "start": float(parameter.start),
            "description": parameter.description,
        }
        if parameter.unit:
            entry["unit"] = parameter.unit
        variables.append(entry)
    for name, description in outputs:
        output: dict[str, object] = {"name": name, "causality": "output"}
        output["type"] = "Boolean" if name == "sat" else "Real"
        output["description"] = description
        variables.append(output)
    horizon_text = "inf" if math.isinf(horizon) else f"{horizon:.12g}"  # 0.3, not 0.30000000000000004
    model: dict[str, object] = {
        "description": f"pSTL monitor (pomsrl {__version__}) of: {text.strip()}; horizon {horizon_text} s"
        + (f" = {steps} steps" if steps is not None else "")
        + f" at dt = {config.dt:g} s",
        "fmi3": True,
        "stop_time": float(config.stop_time),
        "step_size": float(config.dt),
        "variable_step": False,
        "nonfinite_inputs": True,
        "units": {unit: UNITS.get(unit, {}) for unit in sorted(units)},
        "annotation": {
            "tag": "pSTLMonitor",
            "formula": text,
            "canonical": canonical,
            "dt": repr(float(config.dt)),
            "horizon": horizon_text,
            "horizon_steps": "inf" if steps is None else str(steps),
            "max_multiple": str(config.max_multiple),
            "pomsrl_version": __version__,
        },
        "variables": variables,
        "internal": csource.internal_fields(program),
    }
    header = (
        f"# Generated by pomsrl {__version__} (pomsrl.monitor.fmu) for the pSTL spec below: do not edit.\n"
        f"# {' '.join(text.split())}\n"
    )
    return header + tomli_w.dumps({"model": model})
