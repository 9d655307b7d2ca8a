"""Export a pSTL spec as an FMU: the monitor's model folder, built on pomsrl's FMU framework.

The two engines stay apart (neither imports the other): :mod:`pomsrl.monitor.fmu` writes the
model folder from the lowered program and the kernel, :func:`pomsrl.fmus.build_folder`
compiles and zips it, and this module, in the application layer, joins them and adds what
only the case study knows: the CasADi safe distances ``d_f_safe``/``d_b_safe`` as generated C
with their limits (read from a scenario) as FMU parameters.
"""

from __future__ import annotations

import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pomsrl.fmus import BuildResult, build_folder
from pomsrl.monitor import expression_signal
from pomsrl.monitor.errors import ExportError
from pomsrl.monitor.fmu import CSignal, MonitorFmuConfig, MonitorModel, write_model


@dataclass(frozen=True)
class ExportConfig:
    """What ``pomsrl spec export-fmu`` is asked for.

    :param formula: the spec text.
    :param dt: sampling step (s), the FMU's communication step.
    :param out: the FMI 2 file; the FMI 3 one goes to ``fmi3/<name>`` beside it.
    :param name: modelIdentifier; default the stem of ``out``.
    :param derived: ``"NAME = EXPR"`` expressions, or the bare names ``d_f_safe``/``d_b_safe``
        (the case study's CasADi safe distances, as C with their limits as parameters).
    :param safe_distances: variant of the safe distances (``"derived"`` or ``"paper"``), or
        None; given, both distances are available to the spec.
    :param scenario: scenario that states the limits (start values of the parameters).
    :param units: signal -> unit.
    :param outputs: ``"rho"`` or ``"all"``.
    :param fmi_versions: which FMUs to write.
    :param max_multiple: accepted communication steps are k*dt for k <= this.
    :param stop_time: DefaultExperiment stop time.
    :param force: rebuild even when the FMU at ``out`` is up to date.
    """

    formula: str
    dt: float
    out: Path
    name: str | None = None
    derived: Sequence[str] = ()
    safe_distances: str | None = None
    scenario: str = "car_following"
    units: Mapping[str, str] = field(default_factory=dict)
    outputs: str = "rho"
    fmi_versions: Sequence[int] = (2, 3)
    max_multiple: int = 1
    stop_time: float = 10.0
    force: bool = False


@dataclass(frozen=True)
class ExportResult:
    """The model that was written and the FMUs built from it."""

    model: MonitorModel
    builds: list[BuildResult]


def _safe_distances(names: Sequence[str], variant: str, scenario: str) -> list[CSignal]:
    from pomsrl.carfollowing.defaults import scenario_file
    from pomsrl.carfollowing.safety import SafeDistanceParams
    from pomsrl.carfollowing.safety.fmu import safe_distance_c_signals
    from pomsrl.cosim.scenario import load_scenario

    params = SafeDistanceParams.from_scenario(load_scenario(scenario_file(scenario)))
    return safe_distance_c_signals(params, variant, names)


def derived_signals(texts: Sequence[str], safe_distances: str | None, scenario: str) -> list:
    """``--derived`` texts and ``--safe-distances`` as the FMU's derived signals."""
    from pomsrl.carfollowing.safety import SIGNAL_INPUTS

    expressions, named = [], []
    for text in texts:
        if "=" in text:
            expressions.append(expression_signal(text))
        elif text.strip() in SIGNAL_INPUTS:
            named.append(text.strip())
        else:
            raise ExportError(
                f"--derived {text!r}: give an expression 'NAME = EXPR' or one of the case study's CasADi "
                f"safe distances ({', '.join(SIGNAL_INPUTS)})"
            )
    if safe_distances is not None:
        named = list(dict.fromkeys([*named, *SIGNAL_INPUTS]))
    compiled = _safe_distances(named, safe_distances or "derived", scenario) if named else []
    clash = {e.name for e in expressions} & {c.name for c in compiled}
    if clash:
        raise ExportError(f"derived signal(s) {', '.join(sorted(clash))} defined both as expression and by name")
    return [*expressions, *compiled]


def export_monitor_fmu(config: ExportConfig) -> ExportResult:
    """Write the monitor's model folder in a temporary folder and build the FMUs at ``config.out``."""
    out = Path(config.out)
    if out.suffix != ".fmu":
        raise ExportError(f"--out {out} must name a .fmu file, e.g. --out Monitor.fmu")
    fmu_config = MonitorFmuConfig(
        formula=config.formula,
        dt=config.dt,
        name=config.name or out.stem,
        derived=derived_signals(config.derived, config.safe_distances, config.scenario),
        units=dict(config.units),
        outputs=config.outputs,
        max_multiple=config.max_multiple,
        stop_time=config.stop_time,
    )
    with tempfile.TemporaryDirectory(prefix="pomsrl-monitor-fmu-") as tmp:
        model = write_model(fmu_config, Path(tmp))
        builds = build_folder(model.folder, out, config.fmi_versions, config.force)
    return ExportResult(model, builds)
