/* FMI 2.0 front end (Co-Simulation, and Model Exchange for models with continuous states):
 * every function of fmi2Functions.h is exported (importers such as fmpy bind them all at
 * load), each a thin adapter over fw_core.c. Functions outside this FMU's capabilities log
 * why and return fmi2Error. */
#include "fmi2Functions.h"
#include "fw.h"

#include <stdlib.h>
#include <string.h>

#define INST ((FwInstance *)c)

/* FMI 2 treats the message as a printf format string, so a literal '%' is doubled. */
static void fmi2_sink(const FwInstance *inst, FwStatus status, const char *category, const char *message) {
    const fmi2CallbackFunctions *cb = (const fmi2CallbackFunctions *)inst->callbacks;
    char escaped[1024];
    size_t i = 0;
    if (!cb || !cb->logger) return;
    for (; *message && i + 2 < sizeof escaped; message++) {
        if (*message == '%') escaped[i++] = '%';
        escaped[i++] = *message;
    }
    escaped[i] = '\0';
    cb->logger(cb->componentEnvironment, inst->name, (fmi2Status)status, category, escaped);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    if (!fw_allowed(INST, "fmi2SetDebugLogging", FW_ANY_STATE)) return fmi2Error;
    INST->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->logger) return NULL; /* nowhere to report: the importer must pass a logger */
    if ((fmuType == fmi2CoSimulation && !FW_CO_SIMULATION) || (fmuType == fmi2ModelExchange && !FW_MODEL_EXCHANGE) ||
        (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange)) {
        functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                          FW_MODEL_EXCHANGE && FW_CO_SIMULATION ? "fmi2Instantiate: unknown fmuType."
                          : FW_MODEL_EXCHANGE ? "fmi2Instantiate: this FMU supports Model Exchange only "
                                                "(fmuType=fmi2ModelExchange)."
                                              : "fmi2Instantiate: this FMU supports Co-Simulation only "
                                                "(fmuType=fmi2CoSimulation).");
        return NULL;
    }
    return fw_instantiate(instanceName, fmuGUID, fmi2_sink, functions, NULL, NULL, loggingOn,
                          fmuType == fmi2ModelExchange);
}

void fmi2FreeInstance(fmi2Component c) { fw_free(INST); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!fw_allowed(INST, "fmi2SetupExperiment", FW_INSTANTIATED)) return fmi2Error;
    INST->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return (fmi2Status)fw_enter_init(INST, "fmi2EnterInitializationMode", INST ? INST->time : 0.0);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return (fmi2Status)fw_exit_init(INST, "fmi2ExitInitializationMode");
}

fmi2Status fmi2Terminate(fmi2Component c) { return (fmi2Status)fw_terminate(INST, "fmi2Terminate"); }

fmi2Status fmi2Reset(fmi2Component c) { return (fmi2Status)fw_reset(INST, "fmi2Reset"); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return (fmi2Status)fw_get_real(INST, "fmi2GetReal", vr, nvr, value);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    return (fmi2Status)fw_get_int(INST, "fmi2GetInteger", vr, nvr, (int32_t *)value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    return (fmi2Status)fw_get_bool(INST, "fmi2GetBoolean", vr, nvr, value, sizeof(fmi2Boolean));
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)value;
    return (fmi2Status)fw_no_such_type(INST, "fmi2GetString", "String", vr, nvr);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return (fmi2Status)fw_set_real(INST, "fmi2SetReal", vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    return (fmi2Status)fw_set_int(INST, "fmi2SetInteger", vr, nvr, (const int32_t *)value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    return (fmi2Status)fw_set_bool(INST, "fmi2SetBoolean", vr, nvr, value, sizeof(fmi2Boolean));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)value;
    return (fmi2Status)fw_no_such_type(INST, "fmi2SetString", "String", vr, nvr);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    return (fmi2Status)fw_get_snapshot(INST, "fmi2GetFMUstate", (FwSnapshot **)FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    return (fmi2Status)fw_set_snapshot(INST, "fmi2SetFMUstate", (const FwSnapshot *)FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    return (fmi2Status)fw_free_snapshot(INST, "fmi2FreeFMUstate", (FwSnapshot **)FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    if (!fw_allowed(INST, "fmi2SerializedFMUstateSize", FW_ANY_STATE) || !size) return fmi2Error;
    *size = sizeof(FwSnapshot);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size) {
    return (fmi2Status)fw_serialize(INST, "fmi2SerializeFMUstate", (const FwSnapshot *)FMUstate,
                                    (unsigned char *)serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    return (fmi2Status)fw_deserialize(INST, "fmi2DeSerializeFMUstate", (const unsigned char *)serializedState,
                                      size, (FwSnapshot **)FMUstate);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return (fmi2Status)fw_unsupported(INST, "fmi2GetDirectionalDerivative");
}

/* ---- Model Exchange (refused by a Co-Simulation instance) ---- */

fmi2Status fmi2EnterEventMode(fmi2Component c) { return (fmi2Status)fw_enter_event_mode(INST, "fmi2EnterEventMode"); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    FwStatus status = fw_update_discrete_states(INST, "fmi2NewDiscreteStates");
    if (status == FW_OK && eventInfo) {
        eventInfo->newDiscreteStatesNeeded = fmi2False;
        eventInfo->terminateSimulation = fmi2False;
        eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
        eventInfo->valuesOfContinuousStatesChanged = fmi2False;
        eventInfo->nextEventTimeDefined = fmi2False;
        eventInfo->nextEventTime = 0.0;
    }
    return (fmi2Status)status;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    return (fmi2Status)fw_enter_continuous_time_mode(INST, "fmi2EnterContinuousTimeMode");
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    FwStatus status = fw_completed_integrator_step(INST, "fmi2CompletedIntegratorStep");
    (void)noSetFMUStatePriorToCurrentPoint;
    if (enterEventMode) *enterEventMode = fmi2False;
    if (terminateSimulation) *terminateSimulation = fmi2False;
    return (fmi2Status)status;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) { return (fmi2Status)fw_set_time(INST, "fmi2SetTime", time); }

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    return (fmi2Status)fw_set_states(INST, "fmi2SetContinuousStates", x, nx);
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    return (fmi2Status)fw_get_derivatives(INST, "fmi2GetDerivatives", derivatives, nx);
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    return (fmi2Status)fw_get_event_indicators(INST, "fmi2GetEventIndicators", ni);
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    return (fmi2Status)fw_get_states(INST, "fmi2GetContinuousStates", x, nx);
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    return (fmi2Status)fw_get_nominals(INST, "fmi2GetNominalsOfContinuousStates", x_nominal, nx);
}

/* ---- Co-Simulation ---- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return (fmi2Status)fw_unsupported(INST, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return (fmi2Status)fw_unsupported(INST, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    return (fmi2Status)fw_do_step(INST, "fmi2DoStep", currentCommunicationPoint, communicationStepSize);
}

fmi2Status fmi2CancelStep(fmi2Component c) { return (fmi2Status)fw_unsupported(INST, "fmi2CancelStep"); }

/* doStep always completes synchronously, so its status is final. */
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    if (!fw_allowed(INST, "fmi2GetStatus", FW_ANY_STATE) || !value) return fmi2Error;
    if (s != fmi2DoStepStatus) return (fmi2Status)fw_unsupported(INST, "fmi2GetStatus for this status kind");
    *value = INST->state == FW_ERROR_STATE ? fmi2Error : fmi2OK;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (!fw_allowed(INST, "fmi2GetRealStatus", FW_ANY_STATE) || !value) return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return (fmi2Status)fw_unsupported(INST, "fmi2GetRealStatus for this kind");
    *value = INST->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s, (void)value;
    return (fmi2Status)fw_unsupported(INST, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s, (void)value;
    return (fmi2Status)fw_unsupported(INST, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s, (void)value;
    return (fmi2Status)fw_unsupported(INST, "fmi2GetStringStatus");
}
