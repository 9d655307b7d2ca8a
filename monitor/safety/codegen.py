"""The fast path: a CasADi expression as C, compiled into a tiny Python extension module.

A CasADi ``Function`` call from Python costs tens of microseconds, far too much for one
monitor step; ctypes still costs about a microsecond per call here. So the code CasADi
generates (``CodeGenerator``) is wrapped in a few lines of C that take Python floats
directly (``METH_FASTCALL``) and loop over contiguous float64 buffers for arrays. The
source is hashed; the module is built once into ``$POMSRL_CACHE/safety/`` and
reused by every later process. Input NaN gives NaN out: ``fmax`` would otherwise turn it
into a plausible-looking distance.
"""

from __future__ import annotations

import hashlib
import importlib.util
import logging
import os
import shutil
import subprocess
import sysconfig
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from types import ModuleType

import casadi as ca
import numpy as np

from pomsrl.monitor.safety.errors import SafeDistanceError
from pomsrl.paths import cache_dir as pomsrl_cache_dir

log = logging.getLogger(__name__)


# Python.h must come before any standard header, so it precedes CasADi's code.
_PRELUDE = """#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

"""

_WRAPPER = r"""
#define N_IN {n_in}

static double evaluate(const double* x) {{
    const casadi_real* arg[{sz_arg}];
    casadi_real* res[{sz_res}];
    casadi_int iw[{sz_iw}];
    casadi_real w[{sz_w}];
    double out;
    for (int i = 0; i < N_IN; ++i) {{
        if (isnan(x[i])) return NAN;
        arg[i] = &x[i];
    }}
    res[0] = &out;
    {function}(arg, res, iw, w, 0);
    return out;
}}

static PyObject* fallback = NULL;

static PyObject* set_fallback(PyObject* self, PyObject* function) {{
    Py_XDECREF(fallback);
    Py_INCREF(function);
    fallback = function;
    Py_RETURN_NONE;
}}

static PyObject* call(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {{
    double x[N_IN];
    if (nargs != N_IN) {{
        PyErr_Format(PyExc_TypeError, "{name} takes %d arguments (%zd given)", N_IN, nargs);
        return NULL;
    }}
    for (int i = 0; i < N_IN; ++i) {{
        if (!PyFloat_Check(args[i]) && !PyLong_Check(args[i])) {{
            if (fallback == NULL) {{
                PyErr_SetString(PyExc_TypeError, "{name}: no array fallback set");
                return NULL;
            }}
            return PyObject_Vectorcall(fallback, args, nargs, NULL);
        }}
        x[i] = PyFloat_AsDouble(args[i]);
        if (x[i] == -1.0 && PyErr_Occurred()) return NULL;
    }}
    return PyFloat_FromDouble(evaluate(x));
}}

static PyObject* batch(PyObject* self, PyObject* const* args, Py_ssize_t nargs) {{
    Py_buffer views[N_IN + 1];
    int got = 0;
    PyObject* result = NULL;
    if (nargs != N_IN + 1) {{
        PyErr_Format(PyExc_TypeError, "batch takes %d buffers (%zd given)", N_IN + 1, nargs);
        return NULL;
    }}
    for (; got <= N_IN; ++got) {{
        int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (got == N_IN ? PyBUF_WRITABLE : 0);
        if (PyObject_GetBuffer(args[got], &views[got], flags) != 0) goto done;
        if (views[got].itemsize != 8 || views[got].format == NULL || strcmp(views[got].format, "d") != 0
            || views[got].len != views[0].len) {{
            ++got;
            PyErr_SetString(PyExc_ValueError, "batch needs contiguous float64 buffers of one length");
            goto done;
        }}
    }}
    {{
        Py_ssize_t n = views[0].len / 8;
        double* out = (double*)views[N_IN].buf;
        double x[N_IN];
        for (Py_ssize_t k = 0; k < n; ++k) {{
            for (int i = 0; i < N_IN; ++i) x[i] = ((const double*)views[i].buf)[k];
            out[k] = evaluate(x);
        }}
    }}
    result = Py_None;
    Py_INCREF(result);
done:
    for (int i = 0; i < got; ++i) PyBuffer_Release(&views[i]);
    return result;
}}

static PyMethodDef methods[] = {{
    {{"call", (PyCFunction)(void (*)(void))call, METH_FASTCALL, "floats in C, anything else via the fallback"}},
    {{"set_fallback", set_fallback, METH_O, "the callable for non-float arguments"}},
    {{"batch", (PyCFunction)(void (*)(void))batch, METH_FASTCALL, "inputs..., out"}},
    {{NULL, NULL, 0, NULL}},
}};

static struct PyModuleDef definition = {{PyModuleDef_HEAD_INIT, "{module}", NULL, -1, methods}};

PyMODINIT_FUNC PyInit_{module}(void) {{ return PyModule_Create(&definition); }}
"""


def generate_source(function: ca.Function, module: str) -> str:
    """C source of ``function`` (scalar inputs, one scalar output) plus the Python wrapper."""
    if function.n_out() != 1 or any(function.numel_in(i) != 1 for i in range(function.n_in())):
        raise SafeDistanceError(
            f"the fast path compiles functions of scalars to one scalar; {function.name()!r} "
            f"has inputs {[function.size_in(i) for i in range(function.n_in())]} and "
            f"{function.n_out()} outputs"
        )
    generator = ca.CodeGenerator(module, {"with_header": False, "casadi_real": "double"})
    generator.add(function)
    wrapper = _WRAPPER.format(
        n_in=function.n_in(),
        sz_arg=max(function.sz_arg(), 1),
        sz_res=max(function.sz_res(), 1),
        sz_iw=max(function.sz_iw(), 1),
        sz_w=max(function.sz_w(), 1),
        function=function.name(),
        name=function.name(),
        module=module,
    )
    return _PRELUDE + generator.dump() + wrapper


def _compile(source: str, source_path: Path, target: Path) -> None:
    """Compile into ``target`` atomically, so concurrent builders never load a partial file."""
    compiler = os.environ.get("CC", "cc")
    if shutil.which(compiler) is None:
        raise SafeDistanceError(
            f"no C compiler {compiler!r} on PATH for the safe-distance fast path; "
            "install gcc (apt-get install gcc) or point CC at one"
        )
    include = sysconfig.get_paths()["include"]
    if not (Path(include) / "Python.h").exists():
        raise SafeDistanceError(
            f"Python.h not found in {include}; install the Python development headers "
            "(e.g. apt-get install python3.11-dev)"
        )
    target.parent.mkdir(parents=True, exist_ok=True)
    source_path.write_text(source)
    with tempfile.NamedTemporaryFile(dir=target.parent, suffix=".so", delete=False) as tmp:
        partial = Path(tmp.name)
    command = [compiler, "-O2", "-shared", "-fPIC", f"-I{include}", str(source_path), "-o", str(partial), "-lm"]
    completed = subprocess.run(command, capture_output=True, text=True)
    if completed.returncode != 0:
        partial.unlink(missing_ok=True)
        raise SafeDistanceError(
            f"compiling the safe-distance fast path failed ({' '.join(command)}):\n{completed.stderr}"
        )
    os.replace(partial, target)
    log.info("built %s", target)


def _load(module: str, path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(module, path)
    if spec is None or spec.loader is None:
        raise SafeDistanceError(f"cannot load the compiled fast path {path}; delete it to rebuild")
    loaded = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(loaded)
    return loaded


_LOADED: dict[str, ModuleType] = {}


class CompiledFunction:
    """A compiled scalar CasADi function that broadcasts like numpy.

    :attr:`call` is the C entry itself: floats (Python or numpy) are evaluated without
    leaving C (a few hundred nanoseconds); any other argument is handed to
    :meth:`evaluate_arrays`, which broadcasts to contiguous float64 arrays and evaluates
    every element in one C loop.
    """

    def __init__(self, function: ca.Function, cache_dir: Path | None = None) -> None:
        self.name = function.name()
        self.n_in = function.n_in()
        self.built = False
        digest = hashlib.sha256(generate_source(function, "MODULE").encode()).hexdigest()[:20]
        module = f"pomsrl_sd_{digest}"
        folder = cache_dir or pomsrl_cache_dir() / "safety"
        self.path = folder / (module + sysconfig.get_config_var("EXT_SUFFIX"))
        if module not in _LOADED:
            if not self.path.exists():
                _compile(generate_source(function, module), folder / f"{module}.c", self.path)
                self.built = True
            loaded = _load(module, self.path)
            loaded.set_fallback(lambda *values: _evaluate_arrays(loaded.batch, values, self.name))
            _LOADED[module] = loaded
        self._module = _LOADED[module]
        self.call = self._module.call

    def __call__(self, *values):
        return self.call(*values)

    def evaluate_arrays(self, values: Sequence) -> np.ndarray:
        """Broadcast the inputs and evaluate every element in C (also for 0-d arrays)."""
        return _evaluate_arrays(self._module.batch, values, self.name)


def _evaluate_arrays(batch: Callable[..., None], values: Sequence, name: str) -> np.ndarray:
    """``batch(inputs..., out)`` of the compiled module over the broadcast inputs."""
    try:
        arrays = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in values))
    except (TypeError, ValueError) as error:
        shown = ", ".join(type(v).__name__ for v in values)
        raise SafeDistanceError(
            f"{name} takes numbers or numeric arrays that broadcast together; got ({shown}): {error}"
        ) from error
    out = np.empty(arrays[0].shape, dtype=float)
    # fresh native copies: a strided view of a wire buffer exports the format "=d", not "d",
    # which the C side refuses (found by tests/zenoh/test_fuzz_services.py on BATCH_STEP columns)
    batch(*(np.array(a, dtype=np.float64, order="C") for a in arrays), out)
    return out
