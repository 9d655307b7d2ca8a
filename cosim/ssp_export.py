"""Writing a scenario as an SSP 1.0 archive, so a system built here runs in other SSP tools.

Why: ``pomsrl scenario export-ssp`` hands a co-simulation to libcosim, OMSimulator or any other
SSP importer without retyping it. The archive holds ``SystemStructure.ssd`` and a copy of every
FMU under ``resources/`` (pomsrl's own FMUs included), so it is self-contained.

What other tools see is what SSP 1.0 can say: the components with their connectors and units,
the start values as inline parameter sets, every connection that joins one output to one input
with at most a gain and an offset (an ``ssc:LinearTransformation``), the stop time, and the step
size in the OSP annotation libcosim reads. Everything else (actions, signals, termination,
randomised start values, connections whose source is an expression or that clamp, the step
order, the solver of a Model Exchange instance) goes into an ``org.pomsrl.scenario`` annotation
(TOML text), which :func:`pomsrl.cosim.scenario.load_scenario` reads back so that the round trip reproduces the scenario
exactly. :func:`export_ssp` returns one note per thing other tools will not see.
"""

from __future__ import annotations

import math
import os
import secrets
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import tomli_w

from pomsrl import __version__
from pomsrl.cosim.errors import ScenarioError
from pomsrl.cosim.expressions import VariableRef
from pomsrl.cosim.scenario import ACTION_INSTANCE, SOLVER_OPTIONS, Connection, Scenario, SolverOptions
from pomsrl.cosim.ssp import FMU_TYPE, NS, OSP_ANNOTATION, POMSRL_ANNOTATION, SSD_NAME

_SSV_TYPES = {"Real": "Real", "Float64": "Real", "Integer": "Integer", "Int32": "Integer", "Boolean": "Boolean"}
_SSC_TYPES = {"Real": "Real", "Float64": "Real", "Integer": "Integer", "Int32": "Integer", "Boolean": "Boolean"}
_BASE_UNIT_FIELDS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def export_ssp(scenario: Scenario, out: str | Path) -> list[str]:
    """Write ``scenario`` to ``out`` (an ``.ssp`` file); returns what only pomsrl will read.

    The SSD is validated against the SSP 1.0 schema before the archive is written.
    """
    from lxml import etree

    out = Path(out)
    descriptions = {name: _model_description(name, spec.fmu) for name, spec in scenario.instances.items()}
    resources = _resource_names(scenario)
    in_ssd, in_annotation, notes = _split_connections(scenario, descriptions)

    E = _Maker()
    root = E.ssd(
        "SystemStructureDescription", version="1.0", name=scenario.name, generationTool=f"pomsrl {__version__}"
    )
    system = E.sub(root, "ssd", "System", name=scenario.name)
    elements = E.sub(system, "ssd", "Elements")
    used = _used_variables(scenario, in_ssd)
    units: dict[str, Any] = {}
    for name, spec in scenario.instances.items():
        component = E.sub(elements, "ssd", "Component", name=name, type=FMU_TYPE, source=resources[spec.fmu])
        variables = {v.name: v for v in descriptions[name].modelVariables}
        connectors = [(variables[v], _kind(variables[v])) for v in used[name] if v in variables]
        declared = [(variable, kind) for variable, kind in connectors if kind is not None]
        if declared:
            holder = E.sub(component, "ssd", "Connectors")
            for variable, kind in declared:
                connector = E.sub(holder, "ssd", "Connector", name=variable.name, kind=kind)
                unit = getattr(variable, "unit", None) if _SSC_TYPES.get(variable.type) == "Real" else None
                E.sub(connector, "ssc", _SSC_TYPES.get(variable.type, "Real"), **({"unit": unit} if unit else {}))
                if unit:
                    units.setdefault(unit, _unit_definition(descriptions[name], unit))
        if spec.parameters:
            _parameter_binding(E, component, name, spec.parameters, variables)
    if in_ssd:
        holder = E.sub(system, "ssd", "Connections")
        for connection in in_ssd:
            source = connection.source.single_reference
            assert source is not None  # only single references go to the SSD (_split_connections)
            element = E.sub(
                holder,
                "ssd",
                "Connection",
                startElement=source.instance,
                startConnector=source.variable,
                endElement=connection.target.instance,
                endConnector=connection.target.variable,
            )
            if _units_differ(descriptions, source, connection.target):
                # pomsrl converts only where the scenario says so (its adapter): no automatic conversion
                element.set("suppressUnitConversion", "true")
            adapter = connection.adapter
            if adapter.gain != 1.0 or adapter.offset != 0.0:
                E.sub(element, "ssc", "LinearTransformation", factor=repr(adapter.gain), offset=repr(adapter.offset))
    defined = {name: base for name, base in units.items() if base is not None}
    if defined:
        holder = E.sub(root, "ssd", "Units")
        for name, base in defined.items():
            unit = E.sub(holder, "ssc", "Unit", name=name)
            E.sub(unit, "ssc", "BaseUnit", **base)
    experiment = E.sub(root, "ssd", "DefaultExperiment", startTime="0.0", stopTime=repr(scenario.stop_time))
    osp = E.sub(E.sub(experiment, "ssd", "Annotations"), "ssc", "Annotation", type=OSP_ANNOTATION)
    E.sub(E.sub(osp, "osp", "Algorithm"), "osp", "FixedStepAlgorithm", baseStepSize=repr(scenario.dt))
    annotation = E.sub(E.sub(root, "ssd", "Annotations"), "ssc", "Annotation", type=POMSRL_ANNOTATION)
    E.sub(annotation, "pomsrl", "Scenario").text = etree.CDATA(_pomsrl_part(scenario, in_annotation))
    notes += _pomsrl_only_notes(scenario)

    validate_ssd(root)
    _write_archive(out, etree.tostring(root, pretty_print=True, xml_declaration=True, encoding="UTF-8"), resources)
    return notes


def validate_ssd(root: Any) -> None:
    """Check an SSD element tree against the SSP 1.0 schema (the copy fmpy ships)."""
    from fmpy.ssp.ssd import validate_tree

    try:
        validate_tree(root, "SystemStructureDescription.xsd")
    except Exception as error:  # fmpy raises plain Exception listing "level (line, column): message"
        raise ScenarioError(f"the exported {SSD_NAME} does not validate against SSP 1.0: {error}") from error


class _Maker:
    """Elements in the SSP namespaces with the prefixes libcosim expects."""

    def ssd(self, tag: str, **attributes: str) -> Any:
        from lxml import etree

        return etree.Element(f"{{{NS['ssd']}}}{tag}", nsmap=dict(NS), **attributes)

    def sub(self, parent: Any, prefix: str, tag: str, **attributes: str) -> Any:
        from lxml import etree

        return etree.SubElement(parent, f"{{{NS[prefix]}}}{tag}", **attributes)


def _model_description(name: str, fmu: Path) -> Any:
    from fmpy import read_model_description

    if not fmu.is_file():
        raise ScenarioError(
            f"instance {name!r}: FMU file {fmu} does not exist (build pomsrl's own with `pomsrl fmus build`)"
        )
    return read_model_description(str(fmu))


def _resource_names(scenario: Scenario) -> dict[Path, str]:
    """``resources/<file>`` per distinct FMU file, a suffix where two files share a name."""
    names: dict[Path, str] = {}
    taken: set[str] = set()
    for spec in scenario.instances.values():
        if spec.fmu in names:
            continue
        stem, index = spec.fmu.stem, 1
        candidate = f"resources/{spec.fmu.name}"
        while candidate in taken:
            index += 1
            candidate = f"resources/{stem}_{index}.fmu"
        names[spec.fmu] = candidate
        taken.add(candidate)
    return names


def _split_connections(
    scenario: Scenario, descriptions: Mapping[str, Any]
) -> tuple[list[Connection], list[Any], list[str]]:
    """Connections SSP 1.0 can carry, the raw entries it cannot, and a note on each of those."""
    raw = list(scenario.raw.get("connections", []))
    in_ssd: list[Connection] = []
    in_annotation: list[Any] = []
    notes: list[str] = []
    for index, connection in enumerate(scenario.connections):
        why = _not_in_ssp(connection, descriptions)
        if why is None:
            in_ssd.append(connection)
            continue
        in_annotation.append(raw[index] if index < len(raw) else _connection_table(connection))
        notes.append(
            f"connection {connection.source.text} -> {connection.target}: {why}; other SSP tools leave "
            f"{connection.target} at its start value"
        )
    return in_ssd, in_annotation, notes


def _not_in_ssp(connection: Connection, descriptions: Mapping[str, Any]) -> str | None:
    source = connection.source.single_reference
    if source is None:
        return "its source is an expression (SSP 1.0 joins one output to one input)"
    if math.isfinite(connection.adapter.low) or math.isfinite(connection.adapter.high):
        return "it clamps (SSP 1.0 transformations are linear)"
    variables = {v.name: v for v in descriptions[source.instance].modelVariables}
    variable = variables.get(source.variable)
    if variable is None or variable.causality != "output":
        causality = variable.causality if variable is not None else "unknown"
        return f"its source {source} is not an output (causality {causality!r}) and cannot be a connector"
    return None


def _units_differ(descriptions: Mapping[str, Any], source: VariableRef, target: VariableRef) -> bool:
    def unit(reference: VariableRef) -> str | None:
        for variable in descriptions[reference.instance].modelVariables:
            if variable.name == reference.variable:
                return getattr(variable, "unit", None)
        return None

    return unit(source) != unit(target)


def _connection_table(connection: Connection) -> dict[str, Any]:
    table: dict[str, Any] = {"from": connection.source.text, "to": str(connection.target)}
    adapter = connection.adapter
    table.update(gain=adapter.gain, offset=adapter.offset)
    if math.isfinite(adapter.low) or math.isfinite(adapter.high):
        table["clamp"] = [adapter.low, adapter.high]
    return table


def _used_variables(scenario: Scenario, in_ssd: list[Connection]) -> dict[str, list[str]]:
    """Per instance, the variables to declare as connectors, in first-use order."""
    used: dict[str, list[str]] = {name: [] for name in scenario.instances}

    def add(reference: VariableRef) -> None:
        if reference.instance != ACTION_INSTANCE and reference.variable not in used[reference.instance]:
            used[reference.instance].append(reference.variable)

    for connection in scenario.connections:
        for reference in connection.source.references:
            add(reference)
        add(connection.target)
    for action in scenario.actions.values():
        for target in action.targets:
            add(target.target)
    for table in (scenario.signals, scenario.termination):
        for expression in table.values():
            for reference in expression.references:
                add(reference)
    for name, spec in scenario.instances.items():
        for variable in spec.parameters:
            add(VariableRef(name, variable))
    return used


def _kind(variable: Any) -> str | None:
    """The SSP connector kind of an FMU variable; None for locals, which SSP cannot expose."""
    return {
        "input": "input",
        "output": "output",
        "parameter": "parameter",
        "calculatedParameter": "calculatedParameter",
    }.get(variable.causality)


def _unit_definition(description: Any, unit: str) -> dict[str, str] | None:
    """The SSD ``BaseUnit`` attributes of ``unit`` from the FMU's unit definitions, if it has them."""
    for definition in description.unitDefinitions:
        if definition.name == unit and definition.baseUnit is not None:
            base = definition.baseUnit
            attributes = {key: str(getattr(base, key)) for key in _BASE_UNIT_FIELDS if getattr(base, key, 0)}
            if getattr(base, "factor", 1.0) != 1.0:
                attributes["factor"] = repr(float(base.factor))
            if getattr(base, "offset", 0.0) != 0.0:
                attributes["offset"] = repr(float(base.offset))
            return attributes
    return None


def _parameter_binding(E: _Maker, component: Any, name: str, parameters: Mapping[str, Any], variables: dict) -> None:
    binding = E.sub(E.sub(component, "ssd", "ParameterBindings"), "ssd", "ParameterBinding")
    parameter_set = E.sub(E.sub(binding, "ssd", "ParameterValues"), "ssv", "ParameterSet", version="1.0", name=name)
    holder = E.sub(parameter_set, "ssv", "Parameters")
    for variable_name, value in parameters.items():
        variable = variables.get(variable_name)
        if variable is None:
            raise ScenarioError(f"instance {name!r}: parameter {variable_name!r} is not a variable of its FMU")
        kind = _SSV_TYPES.get(variable.type)
        if kind is None:
            raise ScenarioError(f"instance {name!r}: {variable_name} is of type {variable.type}, which SSP cannot bind")
        text = {"Real": repr(float(value)), "Integer": str(int(value))}.get(kind, str(bool(value)).lower())
        E.sub(E.sub(holder, "ssv", "Parameter", name=variable_name), "ssv", kind, value=text)


def _pomsrl_part(scenario: Scenario, connections: list[Any]) -> str:
    """The TOML text of what SSP 1.0 cannot express."""
    raw = scenario.raw
    part: dict[str, Any] = {"simulation": {"dt": scenario.dt, "order": scenario.order}}
    if connections:
        part["connections"] = connections
    for key in ("actions", "signals", "termination", "randomize"):
        if raw.get(key):
            part[key] = raw[key]
    solvers = {
        name: _solver_table(instance.solver)
        for name, instance in scenario.instances.items()
        if instance.solver is not None
    }
    if solvers:
        part["solvers"] = solvers
    return "\n" + tomli_w.dumps(part)


def _solver_table(solver: SolverOptions) -> dict[str, Any]:
    """A Model Exchange instance's solver as its scenario keys (the options its method takes)."""
    options = {key: getattr(solver, key) for key in SOLVER_OPTIONS[solver.method]}
    return {"solver": solver.method, **{key: value for key, value in options.items() if value is not None}}


def _pomsrl_only_notes(scenario: Scenario) -> list[str]:
    notes = []
    driven = sorted({str(t.target) for a in scenario.actions.values() for t in a.targets})
    if driven:
        actions = ", ".join(scenario.actions)
        notes.append(f"actions ({actions}) are pomsrl's: other tools keep {', '.join(driven)} at their start values")
    if scenario.randomize:
        notes.append("[randomize] is pomsrl's: other tools run the scenario's own start values")
    if scenario.order != "jacobi":
        notes.append(f"the step order {scenario.order!r} is pomsrl's: libcosim steps in Jacobi order")
    for name, instance in scenario.instances.items():
        if instance.solver is not None:
            notes.append(
                f"instance {name} runs as Model Exchange with pomsrl's {instance.solver.method} solver: "
                "other tools choose the FMU's interface and solver themselves"
            )
    return notes


def _write_archive(out: Path, ssd: bytes, resources: Mapping[Path, str]) -> None:
    """Write the archive next to ``out`` under a fresh name, then rename it: a failed export
    leaves no half archive. The partial file is created exclusively (mode "x") rather than by
    ``mkstemp``, whose 0600 the rename would keep: the archive is an output like any other and
    gets the mode the umask gives (0644 under umask 022)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.parent / f".{out.stem}-{secrets.token_hex(6)}.ssp"
    try:
        with zipfile.ZipFile(partial, "x", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr(SSD_NAME, ssd)
            for fmu, name in resources.items():
                archive.write(fmu, name)
        os.replace(partial, out)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
