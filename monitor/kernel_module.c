/* CPython bindings of kernel.c: the per-step call must cost far less than a ctypes call
 * (~0.5-0.8 us here), so the hot path is a METH_FASTCALL function that reads the sample
 * mapping, fills the input row and steps the kernel in one C call. Context addresses come
 * from ctypes (monitor/kernel.py owns the memory); they are plain integers here. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include "kernel.c"

static pstl_ctx *as_ctx(PyObject *address) {
    return (pstl_ctx *)PyLong_AsVoidPtr(address);
}

/* update(ctx_address, names, on_error, sample) -> float: inputs[0, j] = float(sample[names[j]]),
 * one step, count and remember the result. On any failure (missing name, not a number, NaN
 * refused by the kernel) it returns on_error(sample), which raises the explanatory error. */
static PyObject *update(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 4 || !PyTuple_Check(args[1])) {
        PyErr_SetString(PyExc_TypeError, "update(ctx_address, names: tuple, on_error, sample)");
        return NULL;
    }
    pstl_ctx *c = as_ctx(args[0]);
    if (c == NULL && PyErr_Occurred()) return NULL;
    PyObject *names = args[1], *on_error = args[2], *sample = args[3];
    double *row = (double *)c->inputs;
    Py_ssize_t n = PyTuple_GET_SIZE(names);
    int is_dict = PyDict_Check(sample);
    for (Py_ssize_t j = 0; j < n; j++) {
        PyObject *key = PyTuple_GET_ITEM(names, j), *item;
        if (is_dict) {
            item = PyDict_GetItemWithError(sample, key);
            if (item == NULL) goto refused;
            Py_INCREF(item);
        } else {
            item = PyObject_GetItem(sample, key);
            if (item == NULL) goto refused;
        }
        double value = PyFloat_AsDouble(item);
        Py_DECREF(item);
        if (value == -1.0 && PyErr_Occurred()) goto refused;
        row[j] = value;
    }
    double rho = pstl_step(c);
    if (rho != rho) goto refused;
    c->count++;
    c->last = rho;
    return PyFloat_FromDouble(rho);
refused:
    PyErr_Clear();
    return PyObject_CallOneArg(on_error, sample);
}

/* step(ctx_address) -> float: one step of every monitor from the inputs already in place. */
static PyObject *step(PyObject *self, PyObject *address) {
    pstl_ctx *c = as_ctx(address);
    if (c == NULL && PyErr_Occurred()) return NULL;
    return PyFloat_FromDouble(pstl_step(c));
}

/* since_trace(phi_address, psi_address, n, w, out_address) -> None */
static PyObject *since_trace(PyObject *self, PyObject *args) {
    Py_ssize_t phi, psi, out;
    long long n, w;
    if (!PyArg_ParseTuple(args, "nnLLn", &phi, &psi, &n, &w, &out)) return NULL;
    if (pstl_since_trace((const double *)phi, (const double *)psi, n, w, (double *)out) != 0)
        return PyErr_NoMemory();
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"update", (PyCFunction)(void (*)(void))update, METH_FASTCALL, "fill one sample and step"},
    {"step", step, METH_O, "step every monitor"},
    {"since_trace", since_trace, METH_VARARGS, "offline since over arrays"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_pstl_kernel", NULL, -1, methods};

PyMODINIT_FUNC PyInit__pstl_kernel(void) { return PyModule_Create(&module); }
