"""Running an SSP 1.0 system (``.ssp``) as a scenario.

Why: SSP (System Structure and Parameterization, Modelica Association Project, 1.0) is the
exchange format co-simulation tools share: a zip with ``SystemStructure.ssd`` (components,
their connectors, connections, parameter bindings) and the FMUs under ``resources/``. Reading it
into a :class:`~pomsrl.cosim.scenario.Scenario` lets ``pomsrl simulate SYSTEM.ssp`` (and every
other command that takes a scenario) run a system built in another tool, and run again a system
exported here (:mod:`pomsrl.cosim.ssp_export`).

What SSP 1.0 carries maps one to one: components -> instances, inline or ``.ssv`` parameter
sets -> start values, a connection with an optional ``ssc:LinearTransformation`` -> a
connection with gain and offset, connector units that differ -> a unit conversion from the
SSD's ``Units``, ``DefaultExperiment`` -> stop time. The communication step comes from the OSP
annotation libcosim reads (``osp:FixedStepAlgorithm baseStepSize``). What SSP has no words for
(actions, named signals, termination, expression connections, clamps, randomised start values,
the step order, a Model Exchange instance's solver) travels in a ``org.pomsrl.scenario``
annotation that other tools ignore; a system without it gets one signal per output connector,
named ``component_connector``.

fmpy reads and schema-validates the SSD (``fmpy.ssp.ssd.read_ssd``, SSP 1.0 schema shipped with
fmpy); the few things it does not read (the ``ssc:`` transformations, annotations, units of
connectors) are read here from the same XML.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import shutil
import tempfile
import tomllib
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pomsrl.cosim.errors import ScenarioError
from pomsrl.paths import cache_dir

logger = logging.getLogger(__name__)

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "pomsrl": "urn:pomsrl:ssp:scenario:1",
}
"""XML namespaces by the prefixes libcosim expects literally (it does not resolve namespaces)."""

SSD_NAME = "SystemStructure.ssd"
FMU_TYPE = "application/x-fmu-sharedlibrary"
POMSRL_ANNOTATION = "org.pomsrl.scenario"
"""Annotation type of the scenario parts SSP 1.0 cannot express (TOML text)."""
OSP_ANNOTATION = "com.opensimulationplatform"
DEFAULT_DT = 0.1
"""Step used when the SSD names none (DESIGN.md's default), with a warning."""

_IDENTIFIER_UNSAFE = re.compile(r"[^A-Za-z0-9_]")


def read_ssp_table(path: str | Path) -> tuple[dict[str, Any], Path]:
    """Read and validate an SSP 1.0 archive: its scenario table and the folder its files are in.

    The FMUs are extracted to the cache once; :func:`pomsrl.cosim.scenario.load_scenario`
    turns the table into a scenario (relative FMU paths resolve against the folder). Raises
    :class:`~pomsrl.cosim.errors.ScenarioError` naming the SSD element at fault.
    """
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"SSP file {path} does not exist")
    if not zipfile.is_zipfile(path):
        raise ScenarioError(f"{path} is not an SSP archive (not a zip file with {SSD_NAME})")
    with zipfile.ZipFile(path) as archive:
        if SSD_NAME not in archive.namelist():
            raise ScenarioError(f"{path}: the archive has no {SSD_NAME} at its top level (SSP 1.0, section 6)")
    ssd = _read_ssd(path)
    root = _ssd_root(path)
    folder = _extract(path)
    return _scenario_table(ssd, root, folder, f"{path} ({SSD_NAME})"), folder


def _read_ssd(path: Path) -> Any:
    from fmpy.ssp.ssd import read_ssd

    try:
        return read_ssd(str(path), validate=True)
    except Exception as error:  # fmpy raises plain Exception with the schema's line/column messages
        raise ScenarioError(f"{path}: not a valid SSP 1.0 system description: {error}") from error


def _ssd_root(path: Path) -> Any:
    from lxml import etree

    with zipfile.ZipFile(path) as archive, archive.open(SSD_NAME) as handle:
        return etree.parse(handle).getroot()


def _extract(path: Path) -> Path:
    """The archive's files in ``<cache>/ssp/<stem>-<hash>/``, extracted once per content."""
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    target = cache_dir() / "ssp" / f"{path.stem}-{digest}"
    if target.is_dir():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = Path(tempfile.mkdtemp(prefix=f".{path.stem}-", dir=target.parent))
    try:
        with zipfile.ZipFile(path) as archive:
            archive.extractall(partial)
        os.replace(partial, target)  # atomic: a concurrent reader sees all or nothing
    except OSError:
        shutil.rmtree(partial, ignore_errors=True)
        if not target.is_dir():
            raise
    return target


def _scenario_table(ssd: Any, root: Any, folder: Path, where: str) -> dict[str, Any]:
    """The scenario TOML table equivalent to the SSD (plus the pomsrl annotation, if any)."""
    from fmpy.ssp.ssd import Component

    system = ssd.system
    extra = _pomsrl_annotation(root, where)
    instances: dict[str, Any] = {}
    for element in system.elements:
        if not isinstance(element, Component):
            raise ScenarioError(
                f"{where}: element {element.name!r} is a {type(element).__name__}; pomsrl runs flat systems of "
                "FMU components (flatten nested systems and signal dictionaries in the authoring tool)"
            )
        instances[element.name] = _instance(element, folder, where)
    for name, options in extra.pop("solvers", {}).items():  # a Model Exchange instance's solver
        # (the scenario reader checks the solver keys themselves, naming the instance)
        if name not in instances or not isinstance(options, dict) or {"fmu", "parameters"} & set(options):
            raise ScenarioError(
                f"{where}: the {POMSRL_ANNOTATION} annotation's solver for {name!r} is not a table of solver "
                "options for a component of the system"
            )
        instances[name].update(options)
    units = {unit.name: unit for unit in ssd.units}
    connector_units = _connector_units(root)
    xml_connections = root.findall("ssd:System/ssd:Connections/ssd:Connection", NS)
    connections = [
        _connection(connection, xml, system, (units, connector_units), where)
        for connection, xml in zip(system.connections, xml_connections)
    ]
    simulation: dict[str, Any] = {"dt": _step_size(root, where), "stop_time": _stop_time(root, where)}
    simulation.update(extra.pop("simulation", {}))
    raw: dict[str, Any] = {
        "simulation": simulation,
        "instances": instances,
        "connections": connections + list(extra.pop("connections", [])),
    }
    if "signals" not in extra:
        extra["signals"] = _output_signals(system)
    raw.update(extra)
    return raw


def _pomsrl_annotation(root: Any, where: str) -> dict[str, Any]:
    """The scenario parts SSP cannot carry, from the root's ``org.pomsrl.scenario`` annotation."""
    for annotation in root.findall("ssd:Annotations/ssc:Annotation", NS):
        if annotation.get("type") != POMSRL_ANNOTATION:
            continue
        element = annotation.find("pomsrl:Scenario", NS)
        text = element.text if element is not None else None
        try:
            return tomllib.loads(text or "")
        except tomllib.TOMLDecodeError as error:
            raise ScenarioError(f"{where}: the {POMSRL_ANNOTATION} annotation is not valid TOML: {error}") from None
    return {}


def _instance(component: Any, folder: Path, where: str) -> dict[str, Any]:
    at = f"{where} component {component.name!r}"
    if component.type not in (None, FMU_TYPE):
        raise ScenarioError(f"{at}: type {component.type!r} is not an FMU ({FMU_TYPE}); pomsrl runs FMU components")
    source = component.source or ""
    if "://" in source and not source.startswith("file:"):
        raise ScenarioError(f"{at}: source {source!r} is a URI pomsrl cannot open; put the FMU into the archive")
    source = source.removeprefix("file:")
    if not (folder / source).is_file():
        raise ScenarioError(f"{at}: source {source!r} is not a file in the archive (resources/NAME.fmu)")
    parameters: dict[str, Any] = {}
    for binding in component.parameterBindings:
        if binding.parameterMapping:
            raise ScenarioError(f"{at}: parameter mappings (.ssm) are not supported; bind the values directly")
        for parameter_set in binding.parameterValues:
            for parameter in parameter_set.parameters:
                parameters[(binding.prefix or "") + parameter.name] = _parameter_value(parameter, at)
    return {"fmu": source, "parameters": parameters}


def _parameter_value(parameter: Any, where: str) -> float | int | bool:
    kind, value = parameter.type, parameter.value
    if kind == "Real":
        return float(value)
    if kind in ("Integer", "Enumeration"):
        return int(value)
    if kind == "Boolean":
        return str(value).strip().lower() in ("true", "1")
    raise ScenarioError(
        f"{where}: parameter {parameter.name!r} is of type {kind}; start values are Real, Integer or Boolean"
    )


_UnitTables = tuple[Mapping[str, Any], Mapping[tuple[str, str], str]]


def _connector_units(root: Any) -> dict[tuple[str, str], str]:
    """The ``unit`` of each component connector's ``ssc:Real``, by (component, connector)."""
    units = {}
    for component in root.iterfind("ssd:System/ssd:Elements/ssd:Component", NS):
        for connector in component.iterfind("ssd:Connectors/ssd:Connector", NS):
            real = connector.find("ssc:Real", NS)
            if real is not None and real.get("unit"):
                units[(component.get("name"), connector.get("name"))] = real.get("unit")
    return units


def _connection(connection: Any, xml: Any, system: Any, units: _UnitTables, where: str) -> dict[str, Any]:
    """One SSD connection as a scenario connection table (direction from the connector kinds)."""
    at = (
        f"{where} connection {connection.startElement}.{connection.startConnector} -> "
        f"{connection.endElement}.{connection.endConnector}"
    )
    if connection.startElement is None or connection.endElement is None:
        raise ScenarioError(f"{at}: connections to the system's own connectors are not supported; connect components")
    start = (connection.startElement, connection.startConnector)
    end = (connection.endElement, connection.endConnector)
    for element, name in (start, end):
        if not (element.isidentifier() and name.isidentifier()):
            raise ScenarioError(
                f"{at}: {element}.{name} is not a plain identifier; scenario expressions name variables as "
                "instance.variable with letters, digits and _ only"
            )
    start_kind, end_kind = _connector_kind(system, *start), _connector_kind(system, *end)
    if start_kind == "input" or end_kind == "output":  # SSP's start/end do not give the direction
        start, end = end, start
    gain, offset = 1.0, 0.0
    for child in xml:
        tag = child.tag.split("}")[-1]
        if tag == "LinearTransformation":
            gain, offset = float(child.get("factor", 1.0)), float(child.get("offset", 0.0))
        elif tag.endswith("Transformation"):
            raise ScenarioError(f"{at}: {tag} is not supported; Real connections take a LinearTransformation")
    if xml.get("suppressUnitConversion", "false") not in ("true", "1"):
        factor, shift = _unit_conversion(start, end, units, at)
        gain, offset = gain * factor, gain * shift + offset
    table: dict[str, Any] = {"from": f"{start[0]}.{start[1]}", "to": f"{end[0]}.{end[1]}"}
    if gain != 1.0:
        table["gain"] = gain
    if offset != 0.0:
        table["offset"] = offset
    return table


def _connector(system: Any, element: str, name: str) -> Any:
    for candidate in system.elements:
        if candidate.name == element:
            for connector in candidate.connectors:
                if connector.name == name:
                    return connector
    return None


def _connector_kind(system: Any, element: str, name: str) -> str | None:
    connector = _connector(system, element, name)
    return connector.kind if connector is not None else None


def _unit_conversion(
    start: tuple[str, str], end: tuple[str, str], units: _UnitTables, where: str
) -> tuple[float, float]:
    """Factor and offset from the start connector's unit to the end connector's (SSP 1.0, 5.3.3)."""
    definitions, connector_units = units
    source, target = connector_units.get(start), connector_units.get(end)
    if source is None or target is None or source == target:
        return 1.0, 0.0
    if source not in definitions or target not in definitions:
        missing = ", ".join(repr(u) for u in (source, target) if u not in definitions)
        raise ScenarioError(
            f"{where}: units {source!r} and {target!r} differ and {missing} is not defined in the SSD's Units"
        )
    a, b = definitions[source], definitions[target]
    exponents = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
    if any(getattr(a, e) != getattr(b, e) for e in exponents):
        raise ScenarioError(f"{where}: cannot convert {source!r} to {target!r}: they measure different quantities")
    # for each unit, SI value = factor * value + offset
    return a.factor / b.factor, (a.offset - b.offset) / b.factor


def _step_size(root: Any, where: str) -> float:
    for algorithm in root.iterfind(
        "ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS
    ):
        return float(algorithm.get("baseStepSize"))
    logger.warning(
        "%s: the system names no communication step (SSP 1.0 has none; libcosim reads "
        "osp:FixedStepAlgorithm baseStepSize in the DefaultExperiment's annotations); using %g s",
        where,
        DEFAULT_DT,
    )
    return DEFAULT_DT


def _stop_time(root: Any, where: str) -> float:
    experiment = root.find("ssd:DefaultExperiment", NS)
    start = float(experiment.get("startTime", 0.0)) if experiment is not None else 0.0
    if start != 0.0:
        raise ScenarioError(f"{where}: DefaultExperiment startTime={start:g}; pomsrl's episodes start at t = 0")
    if experiment is None or experiment.get("stopTime") is None:
        return 30.0
    return float(experiment.get("stopTime"))


def _output_signals(system: Any) -> dict[str, str]:
    """One signal per output connector, ``component_connector`` (made an identifier)."""
    signals = {}
    for element in system.elements:
        for connector in element.connectors:
            if connector.kind == "output":
                name = _IDENTIFIER_UNSAFE.sub("_", f"{element.name}_{connector.name}")
                signals[name] = f"{element.name}.{connector.name}"
    return signals
