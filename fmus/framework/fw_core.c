/* Version-neutral core of the FMI framework: call states, logging, variable access,
 * stepping, reset and FMU state copies. See fw.h for why this split exists. */
#include "fw.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define FW_GETTABLE (FW_INIT_MODE | FW_STEP_MODE | FW_TERMINATED | FW_ERROR_STATE | FW_EVENT_MODE | FW_CONT_TIME_MODE)
#define FW_ME_RUNNING (FW_EVENT_MODE | FW_CONT_TIME_MODE)

static const char *state_name(FwState state) {
    switch (state) {
    case FW_INSTANTIATED: return "Instantiated";
    case FW_INIT_MODE: return "InitializationMode";
    case FW_STEP_MODE: return "StepMode";
    case FW_TERMINATED: return "Terminated";
    case FW_EVENT_MODE: return "EventMode";
    case FW_CONT_TIME_MODE: return "ContinuousTimeMode";
    default: return "Error";
    }
}

static const char *type_name(FwType type) {
    switch (type) {
    case FW_REAL: return "Real/Float64";
    case FW_INTEGER: return "Integer/Int32";
    default: return "Boolean";
    }
}

static const char *category_of(FwStatus status) {
    switch (status) {
    case FW_OK: return "logAll";
    case FW_WARNING: return "logStatusWarning";
    case FW_DISCARD: return "logStatusDiscard";
    default: return "logStatusError";
    }
}

void fw_log(const FwInstance *inst, FwStatus status, const char *fmt, ...) {
    char message[512];
    va_list args;
    if (!inst || !inst->sink || (status == FW_OK && !inst->logging_on)) return;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    inst->sink(inst, status, category_of(status), message);
}

int fw_allowed(const FwInstance *inst, const char *function, unsigned allowed) {
    if (!inst) return 0; /* no logger to report to: the caller returns an error status */
    if (inst->state & allowed) return 1;
    fw_log(inst, FW_ERROR, "%s must not be called in state %s.", function, state_name(inst->state));
    return 0;
}

static char *copy_string(const char *text) {
    size_t n = strlen(text) + 1;
    char *copy = malloc(n);
    if (copy) memcpy(copy, text, n);
    return copy;
}

FwInstance *fw_instantiate(const char *name, const char *token, FwLogSink sink, const void *callbacks,
                           void *environment, void (*log_message)(void), int logging_on, int model_exchange) {
    FwInstance probe; /* a stack instance so errors can be logged before allocation */
    FwInstance *inst;
    memset(&probe, 0, sizeof probe);
    probe.name = (char *)(name ? name : "?");
    probe.sink = sink;
    probe.callbacks = callbacks;
    probe.environment = environment;
    probe.log_message = log_message;
    if (!name || !name[0]) {
        fw_log(&probe, FW_ERROR, "Missing instance name: pass a non-empty instanceName to instantiate.");
        return NULL;
    }
    if (!token || strcmp(token, INSTANTIATION_TOKEN) != 0) {
        fw_log(&probe, FW_ERROR,
               "Wrong GUID/instantiation token \"%s\" for %s: this binary expects \"%s\". "
               "Use the modelDescription.xml shipped in the same .fmu (rebuild with `pomsrl fmus build`).",
               token ? token : "(null)", MODEL_IDENTIFIER, INSTANTIATION_TOKEN);
        return NULL;
    }
    inst = calloc(1, sizeof *inst);
    if (!inst || !(inst->name = copy_string(name))) {
        free(inst);
        fw_log(&probe, FW_FATAL, "Out of memory while instantiating %s.", name);
        return NULL;
    }
    inst->sink = sink;
    inst->callbacks = callbacks;
    inst->environment = environment;
    inst->log_message = log_message;
    inst->logging_on = logging_on;
    inst->model_exchange = model_exchange;
    inst->state = FW_INSTANTIATED;
    model_set_start_values(&inst->m);
    fw_log(inst, FW_OK, "Instantiated %s.", MODEL_IDENTIFIER);
    return inst;
}

void fw_free(FwInstance *inst) {
    if (!inst) return;
    free(inst->name);
    free(inst);
}

FwStatus fw_enter_init(FwInstance *inst, const char *function, double start_time) {
    if (!fw_allowed(inst, function, FW_INSTANTIATED)) return FW_ERROR;
    inst->time = start_time;
    inst->state = FW_INIT_MODE;
    inst->init_dirty = 1;
    return FW_OK;
}

/* Outputs read in initialization mode must reflect the parameters set so far. */
static FwStatus refresh_initial_outputs(FwInstance *inst) {
    FwStatus status;
    if (inst->state != FW_INIT_MODE || !inst->init_dirty) return FW_OK;
    status = model_initialize(inst, &inst->m);
    if (status <= FW_WARNING) inst->init_dirty = 0;
    inst->derivatives_dirty = 1;
    return status;
}

#if FW_MODEL_EXCHANGE
/* Model Exchange: derivatives (and outputs computed from states) follow the latest time,
 * states and inputs; recomputed only when one of them changed. */
static FwStatus refresh_derivatives(FwInstance *inst) {
    FwStatus status = refresh_initial_outputs(inst);
    if (status > FW_WARNING || !inst->model_exchange || !inst->derivatives_dirty) return status;
    status = model_derivatives(inst, &inst->m);
    if (status <= FW_WARNING) inst->derivatives_dirty = 0;
    return status;
}
#else
static FwStatus refresh_derivatives(FwInstance *inst) { return refresh_initial_outputs(inst); }
#endif

FwStatus fw_exit_init(FwInstance *inst, const char *function) {
    FwStatus status;
    if (!fw_allowed(inst, function, FW_INIT_MODE)) return FW_ERROR;
    status = refresh_initial_outputs(inst);
    if (status > FW_WARNING) {
        inst->state = FW_ERROR_STATE;
        return status;
    }
    inst->state = inst->model_exchange ? FW_EVENT_MODE : FW_STEP_MODE;
    inst->derivatives_dirty = 1;
    return status;
}

FwStatus fw_do_step(FwInstance *inst, const char *function, double t, double h) {
    FwStatus status;
    if (!fw_allowed(inst, function, FW_STEP_MODE)) return FW_ERROR;
    if (!(h > 0.0) || !isfinite(h)) {
        fw_log(inst, FW_ERROR, "%s: communication step size %g must be finite and > 0.", function, h);
        return FW_ERROR;
    }
    if (fabs(t - inst->time) > 1e-9 * fmax(1.0, fabs(t))) {
        fw_log(inst, FW_ERROR,
               "%s: currentCommunicationPoint %.17g does not match the FMU time %.17g; "
               "step from the time reached by the previous doStep.",
               function, t, inst->time);
        return FW_ERROR;
    }
    status = model_do_step(inst, &inst->m, inst->time, h);
    if (status > FW_WARNING) {
        inst->state = FW_ERROR_STATE;
        return status;
    }
    inst->time = t + h;
    return status;
}

FwStatus fw_terminate(FwInstance *inst, const char *function) {
    if (!fw_allowed(inst, function, FW_STEP_MODE | FW_INIT_MODE | FW_ERROR_STATE | FW_ME_RUNNING)) return FW_ERROR;
    inst->state = FW_TERMINATED;
    return FW_OK;
}

FwStatus fw_reset(FwInstance *inst, const char *function) {
    if (!fw_allowed(inst, function, FW_ANY_STATE)) return FW_ERROR;
    model_set_start_values(&inst->m);
    inst->time = 0.0;
    inst->init_dirty = 0;
    inst->state = FW_INSTANTIATED;
    return FW_OK;
}

/* Finds the table row of a value reference of the expected type, or logs why not. */
static const FwVariable *lookup(const FwInstance *inst, const char *function, unsigned vr, FwType type) {
    const FwVariable *v;
    if (vr >= FW_NUM_VARIABLES) {
        fw_log(inst, FW_ERROR, "%s: unknown value reference %u (%s has 0..%d).", function, vr,
               MODEL_IDENTIFIER, FW_NUM_VARIABLES - 1);
        return NULL;
    }
    v = &FW_VARIABLES[vr];
    if (v->type != type) {
        fw_log(inst, FW_ERROR, "%s: variable \"%s\" (value reference %u) is %s, not %s.", function, v->name, vr,
               type_name(v->type), type_name(type));
        return NULL;
    }
    return v;
}

/* The FMI rules for which variables may be set in which state, in one place. */
static int settable(FwInstance *inst, const char *function, unsigned vr, const FwVariable *v) {
    unsigned allowed;
    const char *hint;
    switch (v->causality) {
    case FW_INPUT:
        allowed = FW_INSTANTIATED | FW_INIT_MODE | FW_STEP_MODE | FW_ME_RUNNING;
        hint = "inputs can be set before doStep";
        break;
    case FW_PARAMETER:
        if (v->variability == FW_TUNABLE) {
            allowed = FW_INSTANTIATED | FW_INIT_MODE | FW_STEP_MODE | FW_EVENT_MODE;
            hint = "tunable parameters can be set before doStep (Model Exchange: in event mode)";
        } else {
            allowed = FW_INSTANTIATED | FW_INIT_MODE;
            hint = "fixed parameters can be set only before exitInitializationMode (reset the FMU to change them)";
        }
        break;
    default:
        fw_log(inst, FW_ERROR, "%s: variable \"%s\" (value reference %u) is %s and cannot be set.", function,
               v->name, vr,
               v->causality == FW_OUTPUT  ? "an output"
               : v->causality == FW_LOCAL ? "a state derivative"
                                          : "the independent variable");
        return 0;
    }
    if (inst->state & allowed) return 1;
    fw_log(inst, FW_ERROR, "%s: cannot set \"%s\" (value reference %u) in state %s: %s.", function, v->name, vr,
           state_name(inst->state), hint);
    return 0;
}

/* Copies one Boolean between the importer's element (elem bytes: int or bool) and ModelData's int32_t. */
static void copy_bool(unsigned char *slot, size_t elem, int32_t *stored, int writing) {
    if (writing) {
        *stored = elem == 1 ? (*slot != 0) : (*(const int *)(const void *)slot != 0);
    } else if (elem == 1) {
        *slot = (unsigned char)(*stored != 0);
    } else {
        *(int *)(void *)slot = *stored != 0;
    }
}

/* Shared body of the typed accessors; elem is the C element size of the value array. */
static FwStatus transfer(FwInstance *inst, const char *function, FwType type, const unsigned vr[], size_t n,
                       void *values, size_t elem, int writing) {
    size_t i;
    FwStatus status;
    if (!fw_allowed(inst, function, writing ? FW_ANY_STATE : FW_GETTABLE)) return FW_ERROR;
    if (n > 0 && (!vr || !values)) {
        fw_log(inst, FW_ERROR, "%s: null value reference or value array for %zu values.", function, n);
        return FW_ERROR;
    }
    if (!writing && (status = refresh_derivatives(inst)) > FW_WARNING) return status;
    for (i = 0; i < n; i++) {
        const FwVariable *v = lookup(inst, function, vr[i], type);
        unsigned char *slot = (unsigned char *)values + i * elem;
        if (!v) return FW_ERROR;
        if (v->causality == FW_INDEPENDENT) {
            if (writing) {
                settable(inst, function, vr[i], v);
                return FW_ERROR;
            }
            memcpy(slot, &inst->time, sizeof(double));
            continue;
        }
        if (writing) {
            if (!settable(inst, function, vr[i], v)) return FW_ERROR;
            if (type == FW_REAL && !isfinite(*(const double *)slot) &&
                !(FW_NONFINITE_INPUTS && v->causality == FW_INPUT)) {
                fw_log(inst, FW_ERROR, "%s: value %g for \"%s\" is not finite.", function, *(const double *)slot,
                       v->name);
                return FW_ERROR;
            }
            if (type == FW_BOOLEAN)
                copy_bool(slot, elem, (int32_t *)(void *)((unsigned char *)&inst->m + v->offset), 1);
            else
                memcpy((unsigned char *)&inst->m + v->offset, slot, elem);
            if (inst->state == FW_INIT_MODE) inst->init_dirty = 1;
            inst->derivatives_dirty = 1;
        } else if (type == FW_BOOLEAN) {
            copy_bool(slot, elem, (int32_t *)(void *)((unsigned char *)&inst->m + v->offset), 0);
        } else {
            memcpy(slot, (const unsigned char *)&inst->m + v->offset, elem);
        }
    }
    return FW_OK;
}

FwStatus fw_get_real(FwInstance *inst, const char *function, const unsigned vr[], size_t n, double out[]) {
    return transfer(inst, function, FW_REAL, vr, n, out, sizeof(double), 0);
}

FwStatus fw_set_real(FwInstance *inst, const char *function, const unsigned vr[], size_t n, const double in[]) {
    return transfer(inst, function, FW_REAL, vr, n, (void *)in, sizeof(double), 1);
}

FwStatus fw_get_int(FwInstance *inst, const char *function, const unsigned vr[], size_t n, int32_t out[]) {
    return transfer(inst, function, FW_INTEGER, vr, n, out, sizeof(int32_t), 0);
}

FwStatus fw_set_int(FwInstance *inst, const char *function, const unsigned vr[], size_t n, const int32_t in[]) {
    return transfer(inst, function, FW_INTEGER, vr, n, (void *)in, sizeof(int32_t), 1);
}

FwStatus fw_get_bool(FwInstance *inst, const char *function, const unsigned vr[], size_t n, void *out, size_t size) {
    return transfer(inst, function, FW_BOOLEAN, vr, n, out, size, 0);
}

FwStatus fw_set_bool(FwInstance *inst, const char *function, const unsigned vr[], size_t n, const void *in,
                     size_t size) {
    return transfer(inst, function, FW_BOOLEAN, vr, n, (void *)in, size, 1);
}

FwStatus fw_no_such_type(FwInstance *inst, const char *function, const char *type_name, const unsigned vr[],
                         size_t n) {
    if (!fw_allowed(inst, function, FW_ANY_STATE)) return FW_ERROR;
    if (n == 0) return FW_OK;
    fw_log(inst, FW_ERROR, "%s: %s has no %s variables (value reference %u requested).", function,
           MODEL_IDENTIFIER, type_name, vr ? vr[0] : 0u);
    return FW_ERROR;
}

FwStatus fw_unsupported(const FwInstance *inst, const char *function) {
    fw_log(inst, FW_ERROR, "%s is not supported by %s (an FMU without this capability).", function,
           MODEL_IDENTIFIER);
    return FW_ERROR;
}

/* ---- Model Exchange ---- */

/* The instance is a Model Exchange one in an allowed state; logs why not otherwise. */
static int me_allowed(FwInstance *inst, const char *function, unsigned allowed) {
    if (!inst) return 0;
    if (!inst->model_exchange) {
        fw_log(inst, FW_ERROR, "%s is a Model Exchange function, but this instance of %s is a Co-Simulation one.",
               function, MODEL_IDENTIFIER);
        return 0;
    }
    return fw_allowed(inst, function, allowed);
}

/* The importer's vector length must be the model's number of continuous states. */
static int states_match(FwInstance *inst, const char *function, const void *values, size_t n) {
    if (n == FW_NUM_STATES && (values || n == 0)) return 1;
    fw_log(inst, FW_ERROR, "%s: %s has %d continuous states; got a vector of %zu%s.", function, MODEL_IDENTIFIER,
           FW_NUM_STATES, n, values ? "" : " (null)");
    return 0;
}

FwStatus fw_enter_event_mode(FwInstance *inst, const char *function) {
    if (!me_allowed(inst, function, FW_ME_RUNNING)) return FW_ERROR;
    inst->state = FW_EVENT_MODE;
    return FW_OK;
}

FwStatus fw_update_discrete_states(FwInstance *inst, const char *function) {
    return me_allowed(inst, function, FW_EVENT_MODE) ? FW_OK : FW_ERROR;
}

FwStatus fw_enter_continuous_time_mode(FwInstance *inst, const char *function) {
    if (!me_allowed(inst, function, FW_EVENT_MODE)) return FW_ERROR;
    inst->state = FW_CONT_TIME_MODE;
    return FW_OK;
}

FwStatus fw_completed_integrator_step(FwInstance *inst, const char *function) {
    return me_allowed(inst, function, FW_CONT_TIME_MODE) ? FW_OK : FW_ERROR;
}

FwStatus fw_set_time(FwInstance *inst, const char *function, double time) {
    if (!me_allowed(inst, function, FW_ME_RUNNING)) return FW_ERROR;
    if (!isfinite(time)) {
        fw_log(inst, FW_ERROR, "%s: time %g is not finite.", function, time);
        return FW_ERROR;
    }
    inst->time = time;
    inst->derivatives_dirty = 1;
    return FW_OK;
}

#if FW_NUM_STATES > 0
#define STATE(i) (*(double *)(void *)((unsigned char *)&inst->m + FW_STATE_OFFSETS[i]))
#define DERIVATIVE(i) (*(double *)(void *)((unsigned char *)&inst->m + FW_DERIVATIVE_OFFSETS[i]))
#endif

FwStatus fw_set_states(FwInstance *inst, const char *function, const double x[], size_t nx) {
    size_t i;
    if (!me_allowed(inst, function, FW_ME_RUNNING) || !states_match(inst, function, x, nx)) return FW_ERROR;
    for (i = 0; i < nx; i++) {
        if (!isfinite(x[i])) {
            fw_log(inst, FW_ERROR, "%s: state %zu = %g is not finite.", function, i, x[i]);
            return FW_ERROR;
        }
    }
#if FW_NUM_STATES > 0
    for (i = 0; i < nx; i++) STATE(i) = x[i];
#endif
    inst->derivatives_dirty = 1;
    return FW_OK;
}

FwStatus fw_get_states(FwInstance *inst, const char *function, double x[], size_t nx) {
    FwStatus status;
    size_t i;
    if (!me_allowed(inst, function, FW_GETTABLE) || !states_match(inst, function, x, nx)) return FW_ERROR;
    if ((status = refresh_initial_outputs(inst)) > FW_WARNING) return status;
#if FW_NUM_STATES > 0
    for (i = 0; i < nx; i++) x[i] = STATE(i);
#else
    (void)i;
#endif
    return status;
}

FwStatus fw_get_derivatives(FwInstance *inst, const char *function, double dx[], size_t nx) {
    FwStatus status;
    size_t i;
    if (!me_allowed(inst, function, FW_GETTABLE) || !states_match(inst, function, dx, nx)) return FW_ERROR;
    if ((status = refresh_derivatives(inst)) > FW_WARNING) return status;
#if FW_NUM_STATES > 0
    for (i = 0; i < nx; i++) dx[i] = DERIVATIVE(i);
#else
    (void)i;
#endif
    return status;
}

FwStatus fw_get_nominals(FwInstance *inst, const char *function, double nominals[], size_t nx) {
    size_t i;
    if (!me_allowed(inst, function, FW_ANY_STATE) || !states_match(inst, function, nominals, nx)) return FW_ERROR;
    for (i = 0; i < nx; i++) nominals[i] = 1.0;
    return FW_OK;
}

FwStatus fw_get_event_indicators(FwInstance *inst, const char *function, size_t ni) {
    if (!me_allowed(inst, function, FW_GETTABLE)) return FW_ERROR;
    if (ni == 0) return FW_OK;
    fw_log(inst, FW_ERROR, "%s: %s has no event indicators (asked for %zu).", function, MODEL_IDENTIFIER, ni);
    return FW_ERROR;
}

FwStatus fw_get_snapshot(FwInstance *inst, const char *function, FwSnapshot **snapshot) {
    if (!fw_allowed(inst, function, FW_ANY_STATE)) return FW_ERROR;
    if (!snapshot) {
        fw_log(inst, FW_ERROR, "%s: the FMU state pointer is null.", function);
        return FW_ERROR;
    }
    if (!*snapshot && !(*snapshot = malloc(sizeof **snapshot))) {
        fw_log(inst, FW_FATAL, "%s: out of memory.", function);
        return FW_FATAL;
    }
    (*snapshot)->state = inst->state;
    (*snapshot)->time = inst->time;
    (*snapshot)->init_dirty = inst->init_dirty;
    (*snapshot)->m = inst->m;
    return FW_OK;
}

FwStatus fw_set_snapshot(FwInstance *inst, const char *function, const FwSnapshot *snapshot) {
    if (!fw_allowed(inst, function, FW_ANY_STATE)) return FW_ERROR;
    if (!snapshot) {
        fw_log(inst, FW_ERROR, "%s: the FMU state is null; get one with GetFMUstate first.", function);
        return FW_ERROR;
    }
    inst->state = snapshot->state;
    inst->time = snapshot->time;
    inst->init_dirty = snapshot->init_dirty;
    inst->m = snapshot->m;
    inst->derivatives_dirty = 1;
    return FW_OK;
}

FwStatus fw_free_snapshot(FwInstance *inst, const char *function, FwSnapshot **snapshot) {
    if (!fw_allowed(inst, function, FW_ANY_STATE)) return FW_ERROR;
    if (snapshot) {
        free(*snapshot);
        *snapshot = NULL;
    }
    return FW_OK;
}

FwStatus fw_serialize(FwInstance *inst, const char *function, const FwSnapshot *snapshot, unsigned char out[],
                      size_t size) {
    if (!fw_allowed(inst, function, FW_ANY_STATE)) return FW_ERROR;
    if (!snapshot || !out || size != sizeof *snapshot) {
        fw_log(inst, FW_ERROR, "%s: need a state and a buffer of exactly %zu bytes (got %zu).", function,
               sizeof *snapshot, size);
        return FW_ERROR;
    }
    memcpy(out, snapshot, sizeof *snapshot);
    return FW_OK;
}

FwStatus fw_deserialize(FwInstance *inst, const char *function, const unsigned char in[], size_t size,
                        FwSnapshot **snapshot) {
    if (!fw_allowed(inst, function, FW_ANY_STATE)) return FW_ERROR;
    if (!in || !snapshot || size != sizeof **snapshot) {
        fw_log(inst, FW_ERROR, "%s: serialized state must be %zu bytes from this build of %s (got %zu).",
               function, sizeof **snapshot, MODEL_IDENTIFIER, size);
        return FW_ERROR;
    }
    if (!*snapshot && !(*snapshot = malloc(sizeof **snapshot))) {
        fw_log(inst, FW_FATAL, "%s: out of memory.", function);
        return FW_FATAL;
    }
    memcpy(*snapshot, in, sizeof **snapshot);
    return FW_OK;
}

int fw_param_ok(const FwInstance *inst, int ok, const char *name, double value, const char *rule) {
    if (!ok)
        fw_log(inst, FW_ERROR, "Parameter %s = %g of %s is invalid: it must be %s.", name, value, MODEL_IDENTIFIER,
               rule);
    return ok;
}

size_t fw_substeps(double h, double max_substep) {
    double n = ceil(h / max_substep - 1e-9); /* tolerance: 0.1 / 0.01 must give 10, not 11 */
    return n < 1.0 ? 1u : (size_t)n;
}

uint64_t fw_rng_next(uint64_t *state) {
    uint64_t z = (*state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

double fw_rng_uniform(uint64_t *state) {
    return (double)(fw_rng_next(state) >> 11) * (1.0 / 9007199254740992.0);
}
