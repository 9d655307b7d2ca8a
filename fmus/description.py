"""Generate modelDescription.xml (FMI 2.0 and FMI 3.0, Co-Simulation and/or Model Exchange) from a model spec.

What fmpy's validation wants (DESIGN.md, measured): inputs with start values, calculated
outputs without, parameters with initial="exact", every unit defined in UnitDefinitions,
a complete ModelStructure; FMI 3 also needs exactly one independent variable (time, vr 0).
Outputs list no dependencies because no model has direct feedthrough: an output changes only
in doStep. At initialisation they may depend on anything (InitialUnknowns without a list).
A model with ``states`` declares them through its generated ``der_<state>`` locals
(``derivative`` attribute, ModelStructure Derivatives / ContinuousStateDerivative); an output
that is a state depends on itself (the state) only, the derivatives on every known.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from pomsrl import __version__
from pomsrl.fmus.model_spec import UNITS, ModelSpec, Variable

GENERATION_TOOL = f"pomsrl {__version__} FMU builder"
LOG_CATEGORIES = {
    "logStatusWarning": "Warnings",
    "logStatusDiscard": "Discarded calls",
    "logStatusError": "Errors: bad calls, bad values, refused functions",
    "logAll": "Informational messages (only with logging on)",
}


def _number(value: float | int) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def _common_header(root: ET.Element, spec: ModelSpec, extra_units: tuple[str, ...] = ()) -> None:
    """UnitDefinitions, LogCategories and DefaultExperiment, in the order both schemas require."""
    definitions = {**{name: UNITS[name] for name in extra_units}, **spec.unit_definitions}
    if definitions:  # the schema wants at least one Unit inside UnitDefinitions
        units = ET.SubElement(root, "UnitDefinitions")
        for name in sorted(definitions):
            unit = ET.SubElement(units, "Unit", name=name)
            if definitions[name]:  # an empty definition: a unit without SI conversion (FMI allows it)
                ET.SubElement(unit, "BaseUnit", {k: _number(v) for k, v in definitions[name].items()})
    categories = ET.SubElement(root, "LogCategories")
    for name, description in LOG_CATEGORIES.items():
        ET.SubElement(categories, "Category", name=name, description=description)
    ET.SubElement(
        root, "DefaultExperiment", startTime="0.0", stopTime=_number(spec.stop_time), stepSize=_number(spec.step_size)
    )


def _annotation(parent: ET.Element, spec: ModelSpec) -> None:
    """The model's ``annotation`` as one element with string attributes (what this tool knows of the model)."""
    if spec.annotation is not None:
        tag, attributes = spec.annotation
        ET.SubElement(parent, tag, dict(attributes))


def _start_text(variable: Variable) -> str:
    if variable.type == "Boolean":
        return "true" if variable.start else "false"
    return _number(variable.start)  # type: ignore[arg-type]


_FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def _attributes(variable: Variable) -> dict[str, str]:
    attributes = {
        "name": variable.name,
        "valueReference": str(variable.value_reference),
        "description": variable.description,
        "causality": variable.causality,
        "variability": variable.variability,
    }
    if variable.causality == "parameter":
        attributes["initial"] = "exact"
    elif variable.causality in ("output", "local"):
        attributes["initial"] = "calculated"
    return attributes


def _output_dependencies(spec: ModelSpec, variable: Variable, index: int) -> str:
    """No input reaches an output within a step; an output that is a state depends on that state."""
    return str(index) if variable.value_reference in spec.states else ""


def _initial_unknowns(spec: ModelSpec) -> tuple[Variable, ...]:
    return tuple(sorted(spec.outputs + spec.derivatives, key=lambda v: v.value_reference))


def _serialize(root: ET.Element) -> str:
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def fmi2_model_description(spec: ModelSpec, guid: str) -> str:
    """modelDescription.xml for FMI 2.0 Co-Simulation."""
    root = ET.Element(
        "fmiModelDescription",
        fmiVersion="2.0",
        modelName=spec.name,
        guid=guid,
        description=spec.description,
        generationTool=GENERATION_TOOL,
        variableNamingConvention="flat",
        numberOfEventIndicators="0",
    )
    if spec.model_exchange:
        ET.SubElement(
            root,
            "ModelExchange",
            modelIdentifier=spec.name,
            completedIntegratorStepNotNeeded="true",
            canGetAndSetFMUstate="true",
            canSerializeFMUstate="true",
            canNotUseMemoryManagementFunctions="true",
        )
    if spec.co_simulation:
        ET.SubElement(
            root,
            "CoSimulation",
            modelIdentifier=spec.name,
            canHandleVariableCommunicationStepSize=str(spec.variable_step).lower(),
            canGetAndSetFMUstate="true",
            canSerializeFMUstate="true",
            canNotUseMemoryManagementFunctions="true",
        )
    _common_header(root, spec)
    if spec.annotation is not None:
        _annotation(ET.SubElement(ET.SubElement(root, "VendorAnnotations"), "Tool", name="pomsrl"), spec)
    variables = ET.SubElement(root, "ModelVariables")
    for variable in spec.variables:
        scalar = ET.SubElement(variables, "ScalarVariable", _attributes(variable))
        typed: dict[str, str] = {}
        if variable.start is not None:
            typed["start"] = _start_text(variable)
        typed.update(_bound_attributes(variable))
        if variable.unit:
            typed["unit"] = variable.unit
        if variable.derivative_of is not None:
            typed["derivative"] = str(variable.derivative_of)
        ET.SubElement(scalar, variable.type, typed)
    structure = ET.SubElement(root, "ModelStructure")
    # FMI 2 refers to variables by 1-based index in ModelVariables, which equals our value reference.
    outputs = ET.SubElement(structure, "Outputs")
    for variable in spec.outputs:
        index = variable.value_reference
        ET.SubElement(outputs, "Unknown", index=str(index), dependencies=_output_dependencies(spec, variable, index))
    if spec.derivatives:
        derivatives = ET.SubElement(structure, "Derivatives")
        for variable in spec.derivatives:
            ET.SubElement(derivatives, "Unknown", index=str(variable.value_reference))
    initial = ET.SubElement(structure, "InitialUnknowns")
    for variable in _initial_unknowns(spec):
        ET.SubElement(initial, "Unknown", index=str(variable.value_reference))
    return _serialize(root)


def _bound_attributes(variable: Variable) -> dict[str, str]:
    """The declared ``min``/``max`` as XML attributes (absent when not declared)."""
    return {key: repr(value) for key, value in (("min", variable.min), ("max", variable.max)) if value is not None}


def fmi3_model_description(spec: ModelSpec, token: str) -> str:
    """modelDescription.xml for FMI 3.0 (Float64/Int32/Boolean variables)."""
    root = ET.Element(
        "fmiModelDescription",
        fmiVersion="3.0",
        modelName=spec.name,
        instantiationToken=token,
        description=spec.description,
        generationTool=GENERATION_TOOL,
        variableNamingConvention="flat",
    )
    if spec.model_exchange:
        ET.SubElement(
            root,
            "ModelExchange",
            modelIdentifier=spec.name,
            needsCompletedIntegratorStep="false",
            canGetAndSetFMUState="true",
            canSerializeFMUState="true",
        )
    if spec.co_simulation:
        ET.SubElement(
            root,
            "CoSimulation",
            modelIdentifier=spec.name,
            canHandleVariableCommunicationStepSize=str(spec.variable_step).lower(),
            canGetAndSetFMUState="true",
            canSerializeFMUState="true",
            hasEventMode="false",
            providesIntermediateUpdate="false",
        )
    _common_header(root, spec, extra_units=("s",))
    variables = ET.SubElement(root, "ModelVariables")
    ET.SubElement(
        variables,
        "Float64",
        name="time",
        valueReference="0",
        causality="independent",
        variability="continuous",
        description="Simulation time",
        unit="s",
    )
    for variable in spec.variables:
        attributes = _attributes(variable)
        if variable.start is not None:
            attributes["start"] = _start_text(variable)
        attributes.update(_bound_attributes(variable))
        if variable.unit:
            attributes["unit"] = variable.unit
        if variable.derivative_of is not None:
            attributes["derivative"] = str(variable.derivative_of)
        ET.SubElement(variables, _FMI3_TYPES[variable.type], attributes)
    structure = ET.SubElement(root, "ModelStructure")
    for variable in spec.outputs:
        vr = variable.value_reference
        ET.SubElement(
            structure, "Output", valueReference=str(vr), dependencies=_output_dependencies(spec, variable, vr)
        )
    for variable in spec.derivatives:
        ET.SubElement(structure, "ContinuousStateDerivative", valueReference=str(variable.value_reference))
    for variable in _initial_unknowns(spec):
        ET.SubElement(structure, "InitialUnknown", valueReference=str(variable.value_reference))
    if spec.annotation is not None:
        _annotation(ET.SubElement(ET.SubElement(root, "Annotations"), "Annotation", type="pomsrl"), spec)
    return _serialize(root)
