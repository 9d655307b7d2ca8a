"""CasADi functions as C signals of the monitor FMU: the generated code, no CasADi at run time.

One :class:`casadi.CodeGenerator` holds every function, so the helpers CasADi emits
(``casadi_fmax``, ``casadi_sq``, ...) are defined once in one translation unit; each signal
gets a small wrapper ``static double <symbol>(const double *x)``. The generated functions
are not exported from the FMU's library (``CASADI_SYMBOL_EXPORT`` is defined empty; the
framework compiles with hidden visibility anyway). A NaN argument gives NaN, as in
:mod:`pomsrl.monitor.safety.codegen`: ``fmax`` would otherwise turn it into a plausible value.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca

from pomsrl.monitor.errors import ExportError
from pomsrl.monitor.fmu.signals import CParameter, CSignal

_WRAPPER = """
static double {symbol}(const double *x) {{
    const casadi_real *arg[{sz_arg}];
    casadi_real *res[{sz_res}];
    casadi_int iw[{sz_iw}];
    casadi_real w[{sz_w}];
    double out;
    int i;
    for (i = 0; i < {n_in}; ++i) {{
        if (isnan(x[i])) return NAN;
        arg[i] = &x[i];
    }}
    res[0] = &out;
    {function}(arg, res, iw, w, 0);
    return out;
}}
"""


@dataclass(frozen=True)
class CasadiDefinition:
    """A derived signal given as a scalar CasADi function of its ``arguments`` (in input order)."""

    name: str
    function: ca.Function
    arguments: tuple[str, ...]
    description: str = ""


def _renamed(function: ca.Function, name: str) -> ca.Function:
    """``function`` under a name of ours, so that two signals never clash in one generated file."""
    if function.is_a("SXFunction"):
        sx = function.sx_in()
        return ca.Function(name, sx, function.call(sx))
    mx = function.mx_in()
    return ca.Function(name, mx, function.call(mx))


def casadi_c_signals(definitions: Sequence[CasadiDefinition], parameters: Sequence[CParameter]) -> list[CSignal]:
    """C signals for ``definitions``; arguments named in ``parameters`` become FMU parameters.

    Raises :class:`~pomsrl.monitor.errors.ExportError` for a function that is not scalar, or
    whose input count differs from its arguments.
    """
    by_name = {p.name: p for p in parameters}
    generator = ca.CodeGenerator("pomsrl_derived", {"with_header": False, "casadi_real": "double"})
    wrappers = []
    for definition in definitions:
        function = definition.function
        if (
            function.n_out() != 1
            or function.numel_out(0) != 1
            or any(function.numel_in(i) != 1 for i in range(function.n_in()))
        ):
            raise ExportError(
                f"derived signal {definition.name!r}: the FMU compiles CasADi functions of scalars to one scalar; "
                f"{function.name()!r} has {function.n_in()} inputs and {function.n_out()} outputs"
            )
        if function.n_in() != len(definition.arguments):
            raise ExportError(
                f"derived signal {definition.name!r}: {function.name()!r} takes {function.n_in()} inputs "
                f"but {len(definition.arguments)} arguments are named ({', '.join(definition.arguments)})"
            )
        renamed = _renamed(function, f"pomsrl_casadi_{definition.name}")
        generator.add(renamed)
        wrappers.append(
            _WRAPPER.format(
                symbol=f"pomsrl_signal_{definition.name}",
                sz_arg=max(renamed.sz_arg(), 1),
                sz_res=max(renamed.sz_res(), 1),
                sz_iw=max(renamed.sz_iw(), 1),
                sz_w=max(renamed.sz_w(), 1),
                n_in=renamed.n_in(),
                function=renamed.name(),
            )
        )
    source = (
        f"/* CasADi {ca.CasadiMeta.version()} generated code for the derived signals "
        f"{', '.join(d.name for d in definitions)}. */\n"
        "#define CASADI_SYMBOL_EXPORT\n" + generator.dump() + "".join(wrappers)
    )
    return [
        CSignal(
            name=d.name,
            arguments=d.arguments,
            parameters=tuple(by_name[a] for a in dict.fromkeys(d.arguments) if a in by_name),
            source=source,
            symbol=f"pomsrl_signal_{d.name}",
            description=d.description,
        )
        for d in definitions
    ]
