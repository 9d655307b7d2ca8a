"""The pSTL monitor as an FMU model: a model folder for pomsrl's FMU framework, no Python inside.

:func:`write_model` writes ``model.toml`` (inputs per signal with units, parameters, the
outputs ``rho``/``sat``/``rho_<k>``, the formula in the model description) and ``model.c``
(the lowered program as C tables run by the monitor's own kernel, plus C for derived
signals). The FMU builder (``pomsrl.fmus.build_folder``) compiles it; ``pomsrl spec
export-fmu`` does both. See docs/pstl.md, "The monitor as an FMU".
"""

from pomsrl.monitor.fmu.casadi_c import CasadiDefinition, casadi_c_signals
from pomsrl.monitor.fmu.model import OUTPUT_CHOICES, MonitorFmuConfig, MonitorModel, write_model
from pomsrl.monitor.fmu.names import check_model_identifier, check_name, name_problem
from pomsrl.monitor.fmu.signals import CParameter, CSignal

__all__ = [
    "OUTPUT_CHOICES",
    "CParameter",
    "CSignal",
    "CasadiDefinition",
    "MonitorFmuConfig",
    "MonitorModel",
    "casadi_c_signals",
    "check_model_identifier",
    "check_name",
    "name_problem",
    "write_model",
]
