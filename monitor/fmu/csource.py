"""``model.c`` of the monitor FMU: the lowered program as C tables, run by the monitor's kernel.

The kernel (``kernel.c``, included verbatim) is the one the online monitor runs, and the
program tables are the lowered program itself (hexadecimal float literals keep every bit), so
the FMU computes what :func:`pomsrl.monitor.evaluate` computes, float for float. What this file
adds is the FMU's side: where the kernel's state lives (``ModelData``, so FMU states and reset
cover it), the step-size rule, the NaN policy as logged errors, and the preview at
initialisation. Timing (``inputs_at_step_end``):

- false (FMI's convention): the inputs set before ``doStep(t, h)`` are the sample at t; after
  the step the outputs give rho at t (one step of latency, like the Sensor FMU). At
  initialisation the outputs preview rho of the initial inputs without taking a sample.
- true (a master that steps this FMU after its sources, Gauss-Seidel): the inputs at
  initialisation are sample 0, and those set before ``doStep(t, h)`` the sample at t + h.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from pomsrl import __version__
from pomsrl.monitor.derived import ExpressionSignal
from pomsrl.monitor.fmu.signals import CParameter, CSignal, c_expression, c_number
from pomsrl.monitor.program import Program


@dataclass(frozen=True)
class ModelCode:
    """Everything ``model.c`` is generated from."""

    formula: str
    program: Program
    dt: float
    max_multiple: int
    measured: tuple[str, ...]
    functions: tuple[CSignal | ExpressionSignal, ...]
    """Derived signals computed in C before each sample, inputs first."""
    parameters: tuple[CParameter, ...]
    subformulas: tuple[tuple[str, int], ...]
    """(output name, kernel slot) of each ``rho_<k>``."""
    atoms: tuple[str, ...]
    """The text of each atom the program checks, as the user wrote it (derived signals not inlined)."""


def internal_fields(program: Program) -> list[dict[str, object]]:
    """The kernel's state as ``internal`` fields of model.toml (saved with every FMU state)."""
    return [
        {"name": "dstate", "ctype": "double", "length": len(program.dstate_init), "description": "window values"},
        {"name": "istate", "ctype": "int64_t", "length": len(program.istate_init), "description": "window indices"},
        {"name": "slots", "ctype": "double", "length": program.n_slots, "description": "robustness of every node"},
        {"name": "samples", "ctype": "int64_t", "description": "samples taken since initialisation"},
    ]


def _comment(text: str) -> str:
    return " ".join(text.split()).replace("*/", "* /")


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("%", "%%") + '"'


def _rows(values: Sequence[str], per_line: int = 8) -> str:
    lines = [", ".join(values[i : i + per_line]) for i in range(0, len(values), per_line)]
    return ",\n    ".join(lines) or "0"


def _derived_code(code: ModelCode) -> tuple[str, dict[str, str]]:
    """C statements computing each derived signal into ``s_<name>``."""
    names = {n: f"m->{n}" for n in code.measured}
    names.update({p.name: f"m->{p.name}" for p in code.parameters})
    lines = []
    for function in code.functions:
        if isinstance(function, ExpressionSignal):
            value = c_expression(function.expression, names)
        else:
            arguments = ", ".join(names[a] for a in function.arguments)
            lines.append(f"    const double x_{function.name}[{len(function.arguments)}] = {{{arguments}}};")
            value = f"{function.symbol}(x_{function.name})"
        lines.append(f"    const double s_{function.name} = {value};")
        names[function.name] = f"s_{function.name}"
    return "\n".join(lines), names


_NAN_INPUT = """static int nan_input(FwInstance *inst, Where *where, const char *name) {
    fw_log(inst, FW_ERROR,
           "%s: input \\"%s\\" is NaN. The pSTL monitor refuses NaN (docs/pstl.md, NaN policy): no sample was "
           "taken; fix the source, or drop or fill the sample before it reaches the monitor.",
           where_text(where), name);
    return 0;
}
"""


def model_source(code: ModelCode) -> str:
    """The text of ``model.c``."""
    program = code.program
    derived_lines, names = _derived_code(code)
    derived = {f.name for f in code.functions}
    sources = "\n".join(dict.fromkeys(f.source for f in code.functions if isinstance(f, CSignal)))
    n_inputs = max(1, len(program.inputs))
    nan_checks = "\n".join(f'    if (isnan(m->{n})) return nan_input(inst, where, "{n}");' for n in code.measured)
    row = "\n".join(f"    row[{j}] = {names[n]};" for j, n in enumerate(program.inputs))
    row = row or "    row[0] = 0.0; /* the spec reads no signal */\n    (void)inst, (void)m, (void)where;"
    rules = [
        f'fw_param_ok(inst, m->{p.name} {">=" if p.inclusive else ">"} {c_number(p.minimum)}, "{p.name}", '
        f'm->{p.name}, "{p.rule}")'
        for p in code.parameters
        if p.minimum is not None
    ]
    param_check = " &\n             ".join(rules) if rules else "1"
    allowed = f" (or k*dt for k = 2..{code.max_multiple})" if code.max_multiple > 1 else ""
    publish = "\n".join(f"    m->{name} = m->slots[{slot}];" for name, slot in code.subformulas)
    atoms = ", ".join(_c_string(a) for a in code.atoms) or '""'
    signal_names = ", ".join(_c_string(n) for n in program.inputs) or '""'
    is_derived = ", ".join("1" if n in derived else "0" for n in program.inputs) or "0"
    nan_input = _NAN_INPUT if code.measured else ""
    return f"""/* Generated by pomsrl {__version__} (pomsrl.monitor.fmu) for the pSTL spec
 *   {_comment(code.formula)}
 * at dt = {code.dt!r} s: do not edit. The monitor's kernel (kernel.c, included) runs the
 * formula's lowered program below, as the online monitor does, so results equal
 * pomsrl.monitor.evaluate float for float. */
#include "fw.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "kernel.c"

{sources}
#define DT {c_number(code.dt)}
#define MAX_MULTIPLE {code.max_multiple}
#define N_CODE {len(program.code)}
#define N_INPUTS {n_inputs}

static const int64_t CODE[N_CODE * 7] = {{
    {_rows([str(int(v)) for v in program.code.ravel()], 7)}
}};
static const double CONSTS[] = {{{", ".join(c_number(float(v)) for v in program.consts)}}};
static const double DSTATE_INIT[] = {{
    {_rows([c_number(float(v)) for v in program.dstate_init])}
}};
static const int64_t ISTATE_INIT[] = {{
    {_rows([str(int(v)) for v in program.istate_init], 16)}
}};
static const char *const SIGNAL_NAMES[] = {{{signal_names}}};
static const int SIGNAL_IS_DERIVED[] = {{{is_derived}}};
static const char *const ATOMS[] = {{{atoms}}};

/* Forget every sample: the kernel's state as the program starts it. */
static void clear_samples(ModelData *m) {{
    memcpy(m->dstate, DSTATE_INIT, sizeof DSTATE_INIT);
    memcpy(m->istate, ISTATE_INIT, sizeof ISTATE_INIT);
    m->samples = 0;
}}

/* Where a sample was refused, for log messages (formatted only then: snprintf costs ~1 us). */
typedef struct {{ double t; int initialising; char text[64]; }} Where;

static const char *where_text(Where *w) {{
    if (w->initialising) return "initialisation";
    snprintf(w->text, sizeof w->text, "doStep at t = %.17g s", w->t);
    return w->text;
}}

{nan_input}
/* Checks the measured inputs, computes the derived signals and fills the kernel's input row. */
static int fill_row(FwInstance *inst, ModelData *m, Where *where, double row[N_INPUTS]) {{
{nan_checks}
{derived_lines}
{row}
    return 1;
}}

/* One sample through the kernel; on NaN it logs the signal or atom and changes no state. */
static FwStatus take_sample(FwInstance *inst, ModelData *m, Where *where, const double row[N_INPUTS]) {{
    int64_t err[3] = {{0, 0, 0}};
    pstl_ctx c;
    double rho;
    c.n_code = N_CODE; c.n_pre = {program.n_pre}; c.n_mon = 1; c.n_slots = {program.n_slots};
    c.n_inputs = N_INPUTS; c.n_dstate = {len(program.dstate_init)}; c.n_istate = {len(program.istate_init)};
    c.root = {program.root}; c.code = CODE; c.consts = CONSTS; c.inputs = row; c.slots = m->slots;
    c.dstate = m->dstate; c.istate = m->istate; c.err = err; c.count = 0; c.last = 0.0;
    rho = pstl_step(&c);
    if (rho != rho) {{
        if (err[0] == 1)
            fw_log(inst, FW_ERROR,
                   "%s: %s \\"%s\\" is NaN. The pSTL monitor refuses NaN (docs/pstl.md, NaN policy): no sample "
                   "was taken.", where_text(where), SIGNAL_IS_DERIVED[err[2]] ? "derived signal" : "input",
                   SIGNAL_NAMES[err[2]]);
        else
            fw_log(inst, FW_ERROR,
                   "%s: atom %s evaluates to NaN (e.g. inf - inf or 0/0); no sample was taken.", where_text(where),
                   ATOMS[err[2]]);
        return FW_ERROR;
    }}
    m->samples++;
    m->rho = rho;
    m->sat = rho >= 0.0;
{publish}
    return FW_OK;
}}

FwStatus model_initialize(FwInstance *inst, ModelData *m) {{
    double row[N_INPUTS];
    Where where = {{0.0, 1, ""}};
    int ok = {param_check};
    if (!ok) return FW_ERROR;
    clear_samples(m);
    if (!fill_row(inst, m, &where, row)) return FW_ERROR;
    if (take_sample(inst, m, &where, row) > FW_WARNING) return FW_ERROR;
    /* FMI timing: the initial outputs preview the initial inputs; doStep(t0, h) takes that sample. */
    if (!m->inputs_at_step_end) clear_samples(m);
    return FW_OK;
}}

FwStatus model_do_step(FwInstance *inst, ModelData *m, double t, double h) {{
    double row[N_INPUTS];
    Where where = {{t, 0, ""}};
    double k = floor(h / DT + 0.5);
    if (k < 1.0 || k > MAX_MULTIPLE || fabs(h - k * DT) > 1e-9 * h) {{
        fw_log(inst, FW_ERROR,
               "%s: communication step size %.17g s is not the monitor's sampling step dt = %.17g s{allowed}. "
               "Step this FMU by dt (its DefaultExperiment stepSize).",
               where_text(&where), h, DT);
        return FW_ERROR;
    }}
    if (!fill_row(inst, m, &where, row)) return FW_ERROR;
    for (; k > 0.0; k -= 1.0)
        if (take_sample(inst, m, &where, row) > FW_WARNING) return FW_ERROR;
    return FW_OK;
}}
"""
