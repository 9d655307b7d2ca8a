/* The shared FMI framework of the pomsrl vehicle FMUs.
 *
 * Why: the FMI API (call-state rules, null checks, logging through the importer's
 * callback, status escalation, FMU state copies, get/set by value reference) is the
 * same for every model, so it is written once here and each model folder holds only
 * its equations (model.c) and its variable list (model.toml). The Python builder
 * (cosim/build_fmus.py) generates "model_vars.h" / "model_vars.c" from model.toml:
 * the ValueReference enum, the ModelData struct and the variable table below.
 *
 * The FMI 2.0 and FMI 3.0 front ends (fmi2.c, fmi3.c) are thin adapters over the
 * version-neutral core in fw_core.c; a model is compiled with exactly one of them.
 */
#ifndef POMSRL_FW_H
#define POMSRL_FW_H

#include <stddef.h>
#include <stdint.h>

/* Same numeric values as fmi2Status and fmi3Status (OK .. Fatal). */
typedef enum { FW_OK = 0, FW_WARNING = 1, FW_DISCARD = 2, FW_ERROR = 3, FW_FATAL = 4 } FwStatus;

/* Call states as bits, so a function's allowed states are one mask. */
typedef enum {
    FW_INSTANTIATED = 1u << 0,
    FW_INIT_MODE = 1u << 1,
    FW_STEP_MODE = 1u << 2,
    FW_TERMINATED = 1u << 3,
    FW_ERROR_STATE = 1u << 4,
    FW_EVENT_MODE = 1u << 5,    /* Model Exchange only */
    FW_CONT_TIME_MODE = 1u << 6 /* Model Exchange only */
} FwState;

#define FW_ANY_STATE                                                                                       \
    (FW_INSTANTIATED | FW_INIT_MODE | FW_STEP_MODE | FW_TERMINATED | FW_ERROR_STATE | FW_EVENT_MODE |      \
     FW_CONT_TIME_MODE)

typedef enum { FW_REAL, FW_INTEGER, FW_BOOLEAN } FwType; /* Booleans are int32_t 0/1 in ModelData */
typedef enum { FW_INDEPENDENT, FW_PARAMETER, FW_INPUT, FW_OUTPUT, FW_LOCAL } FwCausality;
typedef enum { FW_FIXED, FW_TUNABLE, FW_DISCRETE, FW_CONTINUOUS } FwVariability;

/* One row per value reference; row 0 is the independent variable time. */
typedef struct {
    const char *name;
    FwType type;
    FwCausality causality;
    FwVariability variability;
    size_t offset; /* byte offset of the value inside ModelData */
} FwVariable;

#include "model_vars.h" /* generated: MODEL_IDENTIFIER, INSTANTIATION_TOKEN, ValueReference, ModelData,
                          * FW_CO_SIMULATION, FW_MODEL_EXCHANGE, FW_NUM_STATES */

extern const FwVariable FW_VARIABLES[FW_NUM_VARIABLES];
#if FW_NUM_STATES > 0
/* Byte offsets in ModelData of the continuous states and of their derivatives (der_<state>),
 * in the order of model.toml's `states`: the state vector of Model Exchange. */
extern const size_t FW_STATE_OFFSETS[FW_NUM_STATES];
extern const size_t FW_DERIVATIVE_OFFSETS[FW_NUM_STATES];
#endif

struct FwInstance;
/* Version adapter that hands one finished message to the importer's logger. */
typedef void (*FwLogSink)(const struct FwInstance *inst, FwStatus status, const char *category,
                          const char *message);

typedef struct FwInstance {
    char *name;
    FwState state;
    double time;
    int logging_on;
    int init_dirty;          /* a value changed in initialization mode: outputs need recomputing */
    int model_exchange;      /* instantiated for Model Exchange (else Co-Simulation) */
    int derivatives_dirty;   /* Model Exchange: time, a state or an input changed since model_derivatives */
    FwLogSink sink;
    const void *callbacks;   /* FMI 2: const fmi2CallbackFunctions*; FMI 3: unused */
    void *environment;       /* FMI 3: instanceEnvironment */
    void (*log_message)(void); /* FMI 3: fmi3LogMessageCallback, cast back before the call */
    ModelData m;
} FwInstance;

/* The part of an instance that an FMU state saves and restores. */
typedef struct {
    FwState state;
    double time;
    int init_dirty;
    ModelData m;
} FwSnapshot;

/* ---- implemented by each model (fmus/<Model>/model.c) ---- */

/* Compute internal state and outputs from parameters and inputs at the start time.
 * Called whenever outputs are read in initialization mode after a change, and on
 * leaving it, so it must depend only on parameters, inputs and start values. */
FwStatus model_initialize(FwInstance *inst, ModelData *m);

/* Advance the model from t to t + h with inputs held constant. */
FwStatus model_do_step(FwInstance *inst, ModelData *m, double t, double h);

#if FW_NUM_STATES > 0
/* Compute every der_<state> field (and any output that is a function of the states, inputs
 * and time) from ModelData at time inst->time. Model Exchange calls it, lazily, before
 * derivatives or variables are read after a change; a Co-Simulation model_do_step may call it
 * for its own integration. */
FwStatus model_derivatives(FwInstance *inst, ModelData *m);
#endif

/* ---- generated (model_vars.c) ---- */
void model_set_start_values(ModelData *m);

/* ---- core, shared by both FMI versions (fw_core.c) ---- */

/* Logs a printf-style message: errors and warnings always, the rest when logging is on. */
void fw_log(const FwInstance *inst, FwStatus status, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;

/* Null check plus call-state check; logs which function was called in which state. */
int fw_allowed(const FwInstance *inst, const char *function, unsigned allowed);

FwInstance *fw_instantiate(const char *name, const char *token, FwLogSink sink, const void *callbacks,
                           void *environment, void (*log_message)(void), int logging_on, int model_exchange);
void fw_free(FwInstance *inst);
FwStatus fw_enter_init(FwInstance *inst, const char *function, double start_time);
FwStatus fw_exit_init(FwInstance *inst, const char *function);
FwStatus fw_do_step(FwInstance *inst, const char *function, double t, double h);
FwStatus fw_terminate(FwInstance *inst, const char *function);
FwStatus fw_reset(FwInstance *inst, const char *function);

FwStatus fw_get_real(FwInstance *inst, const char *function, const unsigned vr[], size_t n, double out[]);
FwStatus fw_set_real(FwInstance *inst, const char *function, const unsigned vr[], size_t n, const double in[]);
FwStatus fw_get_int(FwInstance *inst, const char *function, const unsigned vr[], size_t n, int32_t out[]);
FwStatus fw_set_int(FwInstance *inst, const char *function, const unsigned vr[], size_t n, const int32_t in[]);
/* Booleans: `size` is the importer's element size (fmi2Boolean: int, fmi3Boolean: bool). */
FwStatus fw_get_bool(FwInstance *inst, const char *function, const unsigned vr[], size_t n, void *out, size_t size);
FwStatus fw_set_bool(FwInstance *inst, const char *function, const unsigned vr[], size_t n, const void *in,
                     size_t size);
/* For value types no model declares (String, Float32, Int8, ...): only n == 0 is valid. */
FwStatus fw_no_such_type(FwInstance *inst, const char *function, const char *type_name, const unsigned vr[],
                         size_t n);
/* For optional FMI functions this framework does not provide. */
FwStatus fw_unsupported(const FwInstance *inst, const char *function);

/* ---- Model Exchange (each refuses unless the instance is a Model Exchange one) ---- */
/* Time events, state events and event indicators are not supported: the event update
 * always converges at once and reports no next event. */
FwStatus fw_enter_event_mode(FwInstance *inst, const char *function);
FwStatus fw_update_discrete_states(FwInstance *inst, const char *function);
FwStatus fw_enter_continuous_time_mode(FwInstance *inst, const char *function);
FwStatus fw_completed_integrator_step(FwInstance *inst, const char *function);
FwStatus fw_set_time(FwInstance *inst, const char *function, double time);
FwStatus fw_set_states(FwInstance *inst, const char *function, const double x[], size_t nx);
FwStatus fw_get_states(FwInstance *inst, const char *function, double x[], size_t nx);
FwStatus fw_get_derivatives(FwInstance *inst, const char *function, double dx[], size_t nx);
FwStatus fw_get_nominals(FwInstance *inst, const char *function, double nominals[], size_t nx);
FwStatus fw_get_event_indicators(FwInstance *inst, const char *function, size_t ni);

FwStatus fw_get_snapshot(FwInstance *inst, const char *function, FwSnapshot **snapshot);
FwStatus fw_set_snapshot(FwInstance *inst, const char *function, const FwSnapshot *snapshot);
FwStatus fw_free_snapshot(FwInstance *inst, const char *function, FwSnapshot **snapshot);
FwStatus fw_serialize(FwInstance *inst, const char *function, const FwSnapshot *snapshot, unsigned char out[],
                      size_t size);
FwStatus fw_deserialize(FwInstance *inst, const char *function, const unsigned char in[], size_t size,
                        FwSnapshot **snapshot);

/* ---- helpers for model equations ---- */

/* Logs and returns 0 when a parameter breaks its rule, so models validate in one line each. */
int fw_param_ok(const FwInstance *inst, int ok, const char *name, double value, const char *rule);

/* Number of equal internal sub-steps of at most max_substep that cover h (>= 1). */
size_t fw_substeps(double h, double max_substep);

/* splitmix64 (Steele, Lea & Flood 2014): small, portable, and fully determined by its state. */
uint64_t fw_rng_next(uint64_t *state);
/* Uniform double in [0, 1) from the top 53 bits of the next output. */
double fw_rng_uniform(uint64_t *state);

#endif
