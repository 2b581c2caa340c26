/* FMI 3.0 co-simulation plumbing of the standalone FMUs of fracimp-fmu, written once for every model.
 *
 * An FMI 3.0 instance wraps an instance of the FMI 2.0 plumbing (fmi2.c, compiled into the same binary
 * with its functions not exported): the variables, checks, tick contract, FMU states and messages are
 * those of the FMI 2.0 FMU, one implementation for both; this file adds what FMI 3.0 asks beyond them,
 * shaped like the Reference FMUs' fmi3Functions.c:
 *   - typed access (Float64 = Real, Int32 = Integer, String; the other types have no variables), with
 *     nValues checked against the value references (every variable is a scalar);
 *   - messages of the FMI 2.0 layer renamed to the FMI 3.0 functions and types before they reach the
 *     logMessage callback;
 *   - with FMI3_CLOCKS (a tick core built with clocks): two time-based periodic input clocks, inClock
 *     (every INPUT_PERIOD; the inputs) and outClock (every FAST_PERIOD; the outputs), and Event Mode.
 *     With eventModeUsed = true the ticks happen in fmi3UpdateDiscreteStates, in the order: the input
 *     partition first (the inputs are sampled), then the output partition (one fast tick on the inputs
 *     sampled last; it is a sampling tick when inClock ticked since the last outClock tick), so when
 *     both clocks tick at once the output tick sees the input set in the same event. fmi3DoStep then
 *     only advances time (the outputs are held). With eventModeUsed = false the FMU ticks by itself
 *     inside fmi3DoStep exactly as the FMI 2.0 FMU does.
 * Functions of other interface types (Model Exchange, Scheduled Execution) and features the FMU does
 * not declare answer fmi3Error with a message saying so.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fracimp_model.h"
#include "fmi2_api.h"
#include "fmi3Functions.h"

/* The FMI 2.0 functions (fmi2.c) this file calls. */
fmi2Component fmi2Instantiate(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                              fmi2Boolean, fmi2Boolean);
void fmi2FreeInstance(fmi2Component);
fmi2Status fmi2SetDebugLogging(fmi2Component, fmi2Boolean, size_t, const fmi2String[]);
fmi2Status fmi2SetupExperiment(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean, fmi2Real);
fmi2Status fmi2EnterInitializationMode(fmi2Component);
fmi2Status fmi2ExitInitializationMode(fmi2Component);
fmi2Status fmi2Terminate(fmi2Component);
fmi2Status fmi2Reset(fmi2Component);
fmi2Status fmi2GetReal(fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]);
fmi2Status fmi2GetInteger(fmi2Component, const fmi2ValueReference[], size_t, fmi2Integer[]);
fmi2Status fmi2GetString(fmi2Component, const fmi2ValueReference[], size_t, fmi2String[]);
fmi2Status fmi2SetReal(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]);
fmi2Status fmi2SetInteger(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Integer[]);
fmi2Status fmi2SetString(fmi2Component, const fmi2ValueReference[], size_t, const fmi2String[]);
fmi2Status fmi2DoStep(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
fmi2Status fmi2GetFMUstate(fmi2Component, fmi2FMUstate *);
fmi2Status fmi2SetFMUstate(fmi2Component, fmi2FMUstate);
fmi2Status fmi2FreeFMUstate(fmi2Component, fmi2FMUstate *);
fmi2Status fmi2SerializedFMUstateSize(fmi2Component, fmi2FMUstate, size_t *);
fmi2Status fmi2SerializeFMUstate(fmi2Component, fmi2FMUstate, fmi2Byte[], size_t);
fmi2Status fmi2DeSerializeFMUstate(fmi2Component, const fmi2Byte[], size_t, fmi2FMUstate *);

#define INSTANCE3_MAGIC 0x46524143494d5033ULL /* "FRACIMP3" */

enum { M_STEP, M_EVENT }; /* the FMI 3.0 mode after initialisation (the FMI 2.0 phase is step mode) */

typedef struct {
    unsigned long long magic;
    fmi2Component inner;
    fmi3LogMessageCallback log;
    fmi3InstanceEnvironment env;
    int logging;
    int event_mode_used;
    int mode;
    int active[2]; /* inClock, outClock set in the current event */
    char msg[2 * FRACIMP_MESSAGE_SIZE]; /* room for a kept message quoted in another */
} Instance3;

/* After the variables of fmi2.c: the independent variable, then the clocks. */
#define VR_TIME ((fmi3ValueReference)fracimp_n_variables)
#if FMI3_CLOCKS
#define VR_IN_CLOCK ((fmi3ValueReference)fracimp_n_variables + 1)
#define VR_OUT_CLOCK ((fmi3ValueReference)fracimp_n_variables + 2)
#endif

/* ------------------------------------------------------------------------------------------ logging */

/* FMI 2.0 names in a message of fmi2.c, and their FMI 3.0 names (applied in order). */
static const char *const RENAMES[][2] = {
    {"fmi2GetReal", "fmi3GetFloat64"}, {"fmi2SetReal", "fmi3SetFloat64"}, {"fmi2GetInteger", "fmi3GetInt32"},
    {"fmi2SetInteger", "fmi3SetInt32"}, {"fmi2SetupExperiment", "fmi3EnterInitializationMode"},
    {"fmi2Instantiate", "fmi3InstantiateCoSimulation"}, {"fmi2DeSerialize", "fmi3Deserialize"},
    {"fmi2", "fmi3"}, {"fmuGUID", "instantiationToken"}, {"FMUstate", "FMUState"}, {"type Real", "type Float64"}, {"type Integer", "type Int32"},
};

/* fmi2.c hands the logger a printf format with every '%' doubled; FMI 3.0 takes the text itself. */
static void translate(const char *in, char *out, size_t size) {
    size_t j = 0, r, n;
    while (*in && j + 1 < size) {
        for (r = 0; r < sizeof RENAMES / sizeof RENAMES[0]; r++) {
            n = strlen(RENAMES[r][0]);
            if (strncmp(in, RENAMES[r][0], n) == 0) break;
        }
        if (r < sizeof RENAMES / sizeof RENAMES[0]) {
            const char *to = RENAMES[r][1];
            while (*to && j + 1 < size) out[j++] = *to++;
            in += n;
        } else {
            if (in[0] == '%' && in[1] == '%') in++;
            out[j++] = *in++;
        }
    }
    out[j] = '\0';
}

static void fmi2_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                        fmi2String message, ...) {
    Instance3 *w = (Instance3 *)env;
    (void)name;
    if (!w->log) return;
    translate(message, w->msg, sizeof w->msg);
    w->log(w->env, (fmi3Status)status, category, w->msg);
}

static void log3(Instance3 *w, fmi3Status status, const char *message) {
    if (w->log && (w->logging || status >= fmi3Warning))
        w->log(w->env, status, status >= fmi3Error ? "logStatusError" : "logAll", message);
}

static Instance3 *instance3(fmi3Instance instance) {
    Instance3 *w = (Instance3 *)instance;
    return w && w->magic == INSTANCE3_MAGIC ? w : NULL;
}

#define INSTANCE(w, instance) Instance3 *w = instance3(instance); if (!w) return fmi3Error

static fmi3Status fail(Instance3 *w, const char *function, const char *text) {
    snprintf(w->msg, sizeof w->msg, "%s: %s", function, text);
    log3(w, fmi3Error, w->msg);
    return fmi3Error;
}

/* A value or call-order error: kept, so that every later step refuses (as in fmi2.c). */
static fmi3Status keep(Instance3 *w, ModelData *d) {
    log3(w, fmi3Error, w->msg);
    if (!d->kept) {
        d->kept = 1;
        memcpy(d->error, w->msg, sizeof d->error);
        d->error[sizeof d->error - 1] = '\0';
    }
    return fmi3Error;
}

static fmi3Status not_provided(fmi3Instance instance, const char *function, const char *why) {
    INSTANCE(w, instance);
    return fail(w, function, why);
}

#define MODEL_EXCHANGE_ONLY(function) \
    not_provided(instance, function, "a Model Exchange function: " MODEL_NAME " is a co-simulation FMU")

/* ------------------------------------------------------------------------------- life cycle */

FMI3_Export const char *fmi3GetVersion(void) { return fmi3Version; }

FMI3_Export fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                                           const fmi3String categories[]) {
    fmi3Status status;
    INSTANCE(w, instance);
    status = (fmi3Status)fmi2SetDebugLogging(w->inner, loggingOn, nCategories, categories);
    if (status == fmi3OK) w->logging = loggingOn ? 1 : 0;
    return status;
}

FMI3_Export fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                      fmi3String resourcePath, fmi3Boolean visible,
                                                      fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                                      fmi3LogMessageCallback logMessage) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateModelExchange: " MODEL_NAME " is a co-simulation FMU only");
    return NULL;
}

FMI3_Export fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3ClockUpdateCallback clockUpdate, fmi3LockPreemptionCallback lockPreemption,
    fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: " MODEL_NAME " is a co-simulation FMU only");
    return NULL;
}

FMI3_Export fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference requiredIntermediateVariables[], size_t nRequiredIntermediateVariables,
    fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3IntermediateUpdateCallback intermediateUpdate) {
    Instance3 *w;
    fmi2CallbackFunctions callbacks;
    (void)earlyReturnAllowed, (void)intermediateUpdate, (void)requiredIntermediateVariables; /* no early return */
#if !FMI3_CLOCKS
    if (eventModeUsed) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateCoSimulation: eventModeUsed = true, but " MODEL_NAME " has no Event Mode "
                       "(hasEventMode = false; the controllers built with --clocks have one)");
        return NULL;
    }
#endif
    if (nRequiredIntermediateVariables > 0) {
        if (logMessage)
            logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                       "fmi3InstantiateCoSimulation: requiredIntermediateVariables must be empty "
                       "(providesIntermediateUpdate = false)");
        return NULL;
    }
    w = (Instance3 *)calloc(1, sizeof *w);
    if (!w) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "fmi3InstantiateCoSimulation: out of memory");
        return NULL;
    }
    w->log = logMessage;
    w->env = instanceEnvironment;
    w->logging = loggingOn ? 1 : 0;
    w->event_mode_used = eventModeUsed ? 1 : 0;
    memset(&callbacks, 0, sizeof callbacks);
    callbacks.logger = fmi2_logger;
    callbacks.componentEnvironment = w;
    w->inner = fmi2Instantiate(instanceName, fmi2CoSimulation, instantiationToken, resourcePath, &callbacks,
                               visible, loggingOn);
    if (!w->inner) {
        free(w);
        return NULL;
    }
    w->magic = INSTANCE3_MAGIC;
    return w;
}

FMI3_Export void fmi3FreeInstance(fmi3Instance instance) {
    Instance3 *w = instance3(instance);
    if (!w) return;
    fmi2FreeInstance(w->inner);
    w->magic = 0;
    free(w);
}

FMI3_Export fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                                   fmi3Float64 tolerance, fmi3Float64 startTime,
                                                   fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    fmi3Status status;
    INSTANCE(w, instance);
    status = (fmi3Status)fmi2SetupExperiment(w->inner, toleranceDefined, tolerance, startTime, stopTimeDefined,
                                             stopTime);
    return status != fmi3OK ? status : (fmi3Status)fmi2EnterInitializationMode(w->inner);
}

FMI3_Export fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    fmi3Status status;
    INSTANCE(w, instance);
    status = (fmi3Status)fmi2ExitInitializationMode(w->inner);
    if (fracimp_instance_data(w->inner)->phase != P_STEP) return status;
    w->mode = w->event_mode_used ? M_EVENT : M_STEP;
    w->active[0] = w->active[1] = 0;
    return status;
}

FMI3_Export fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    ModelData *d;
    INSTANCE(w, instance);
    d = fracimp_instance_data(w->inner);
    if (!w->event_mode_used)
        return fail(w, "fmi3EnterEventMode", "the instance was created with eventModeUsed = false (it ticks "
                    "inside fmi3DoStep)");
    if (d->phase != P_STEP || w->mode != M_STEP) {
        snprintf(w->msg, sizeof w->msg, "fmi3EnterEventMode: allowed only in Step Mode (the FMU is in %s)",
                 d->phase != P_STEP ? "a mode before or after the simulation" : "Event Mode");
        return keep(w, d);
    }
    w->mode = M_EVENT;
    w->active[0] = w->active[1] = 0;
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    ModelData *d;
    INSTANCE(w, instance);
    d = fracimp_instance_data(w->inner);
    if (d->phase != P_STEP || w->mode != M_EVENT) {
        snprintf(w->msg, sizeof w->msg, "fmi3EnterStepMode: allowed only in Event Mode (the FMU is in %s)",
                 d->phase != P_STEP ? "a mode before or after the simulation" : "Step Mode");
        return keep(w, d);
    }
    w->mode = M_STEP;
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3Terminate(fmi3Instance instance) {
    INSTANCE(w, instance);
    return (fmi3Status)fmi2Terminate(w->inner);
}

FMI3_Export fmi3Status fmi3Reset(fmi3Instance instance) {
    INSTANCE(w, instance);
    w->mode = M_STEP;
    w->active[0] = w->active[1] = 0;
    return (fmi3Status)fmi2Reset(w->inner);
}

FMI3_Export fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return not_provided(instance, "fmi3EnterConfigurationMode", "the FMU has no structural parameters");
}

FMI3_Export fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return not_provided(instance, "fmi3ExitConfigurationMode", "the FMU has no structural parameters");
}

/* ------------------------------------------------------------------------------- getters and setters */

/* Every variable is a scalar: nValues must equal nValueReferences (an argument error otherwise). */
static int sizes_differ(Instance3 *w, const char *function, size_t nvr, size_t nValues) {
    if (nValues == nvr) return 0;
    snprintf(w->msg, sizeof w->msg, "%s: nValues = %lu must equal nValueReferences = %lu (every variable of "
             "this FMU is a scalar); nothing was done", function, (unsigned long)nValues, (unsigned long)nvr);
    log3(w, fmi3Error, w->msg);
    return 1;
}

/* A type of which the FMU has no variable: every value reference is an argument error. */
static fmi3Status no_variables(fmi3Instance instance, const char *function, const char *type,
                               const fmi3ValueReference vr[], size_t nvr, const void *values, size_t nValues) {
    INSTANCE(w, instance);
    if (sizes_differ(w, function, nvr, nValues)) return fmi3Error;
    if (nvr == 0) return fmi3OK;
    if (!vr) return fail(w, function, "valueReferences must not be NULL");
    if (!values) return fail(w, function, "values must not be NULL");
    snprintf(w->msg, sizeof w->msg, "%s: value reference %u is not a variable of type %s of this FMU (it has "
             "none of that type); nothing was done", function, (unsigned)vr[0], type);
    log3(w, fmi3Error, w->msg);
    return fmi3Error;
}

#define NO_VARIABLES(Type, ctype)                                                                             \
    FMI3_Export fmi3Status fmi3Get##Type(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,    \
                                         ctype values[], size_t nValues) {                                   \
        return no_variables(instance, "fmi3Get" #Type, #Type, vr, nvr, values, nValues);                     \
    }                                                                                                         \
    FMI3_Export fmi3Status fmi3Set##Type(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,    \
                                         const ctype values[], size_t nValues) {                             \
        return no_variables(instance, "fmi3Set" #Type, #Type, vr, nvr, values, nValues);                     \
    }

NO_VARIABLES(Float32, fmi3Float32)
NO_VARIABLES(Int8, fmi3Int8)
NO_VARIABLES(UInt8, fmi3UInt8)
NO_VARIABLES(Int16, fmi3Int16)
NO_VARIABLES(UInt16, fmi3UInt16)
NO_VARIABLES(UInt32, fmi3UInt32)
NO_VARIABLES(Int64, fmi3Int64)
NO_VARIABLES(UInt64, fmi3UInt64)
NO_VARIABLES(Boolean, fmi3Boolean)

FMI3_Export fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                     size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueSizes;
    return no_variables(instance, "fmi3GetBinary", "Binary", vr, nvr, values, nValues);
}

FMI3_Export fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                     const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueSizes;
    return no_variables(instance, "fmi3SetBinary", "Binary", vr, nvr, values, nValues);
}

FMI3_Export fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                      fmi3Float64 values[], size_t nValues) {
    size_t i;
    fmi3Status status = fmi3OK, one;
    INSTANCE(w, instance);
    if (sizes_differ(w, "fmi3GetFloat64", nvr, nValues)) return fmi3Error;
    for (i = 0; vr && values && i < nvr && vr[i] != VR_TIME; i++) continue;
    if (!vr || !values || i == nvr) return (fmi3Status)fmi2GetReal(w->inner, vr, nvr, values);
    for (i = 0; i < nvr; i++) { /* time among them: one by one */
        if (vr[i] == VR_TIME) {
            values[i] = fracimp_instance_data(w->inner)->t_next;
            continue;
        }
        one = (fmi3Status)fmi2GetReal(w->inner, vr + i, 1, values + i);
        if (one > status) status = one;
    }
    return status;
}

#if FMI3_CLOCKS
/* FMI 3.0 §2.2.8: with eventModeUsed = true a clocked variable is set only in Event Mode while its clock
 * is active. An input (clocked by inClock) set in Step Mode, or in an Event Mode where inClock is not
 * active (not set by fmi3SetClock, or deactivated by fmi3UpdateDiscreteStates): 1 (logged; the call sets
 * none of its values, the instance stays usable). */
static int clocked_input_refused(Instance3 *w, const char *function, const fmi3ValueReference vr[], size_t nvr) {
    size_t i;
    if (!w->event_mode_used || !vr || fracimp_instance_data(w->inner)->phase != P_STEP
        || (w->mode == M_EVENT && w->active[0]))
        return 0;
    for (i = 0; i < nvr; i++)
        if (vr[i] < fracimp_n_variables && fracimp_variables[vr[i]].kind == K_INPUT) {
            snprintf(w->msg, sizeof w->msg, "%s: input %s is clocked by inClock: with eventModeUsed = true it is "
                     "set only in Event Mode while inClock is active (FMI 3.0 §2.2.8), not %s; nothing was set",
                     function, fracimp_variables[vr[i]].name,
                     w->mode == M_STEP ? "in Step Mode" : "in an Event Mode where inClock is not active");
            log3(w, fmi3Error, w->msg);
            return 1;
        }
    return 0;
}
#endif

FMI3_Export fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                      const fmi3Float64 values[], size_t nValues) {
    INSTANCE(w, instance);
    if (sizes_differ(w, "fmi3SetFloat64", nvr, nValues)) return fmi3Error;
#if FMI3_CLOCKS
    if (clocked_input_refused(w, "fmi3SetFloat64", vr, nvr)) return fmi3Error;
#endif
    return (fmi3Status)fmi2SetReal(w->inner, vr, nvr, values);
}

/* fmi3Int32 is int32_t, fmi2Integer int: the same type wherever int has 32 bits (checked here). */
typedef char int32_is_int[sizeof(fmi2Integer) == sizeof(fmi3Int32) ? 1 : -1];

FMI3_Export fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    fmi3Int32 values[], size_t nValues) {
    INSTANCE(w, instance);
    if (sizes_differ(w, "fmi3GetInt32", nvr, nValues)) return fmi3Error;
    return (fmi3Status)fmi2GetInteger(w->inner, vr, nvr, (fmi2Integer *)values);
}

FMI3_Export fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 values[], size_t nValues) {
    INSTANCE(w, instance);
    if (sizes_differ(w, "fmi3SetInt32", nvr, nValues)) return fmi3Error;
    return (fmi3Status)fmi2SetInteger(w->inner, vr, nvr, (const fmi2Integer *)values);
}

FMI3_Export fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                     fmi3String values[], size_t nValues) {
    INSTANCE(w, instance);
    if (sizes_differ(w, "fmi3GetString", nvr, nValues)) return fmi3Error;
    return (fmi3Status)fmi2GetString(w->inner, vr, nvr, values);
}

FMI3_Export fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                     const fmi3String values[], size_t nValues) {
    INSTANCE(w, instance);
    if (sizes_differ(w, "fmi3SetString", nvr, nValues)) return fmi3Error;
    return (fmi3Status)fmi2SetString(w->inner, vr, nvr, values);
}

FMI3_Export fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                                           size_t *nDependencies) {
    (void)valueReference, (void)nDependencies;
    return not_provided(instance, "fmi3GetNumberOfVariableDependencies", "not provided "
                        "(providesPerElementDependencies = false; the modelDescription lists the dependencies)");
}

FMI3_Export fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                                   size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                                   size_t elementIndicesOfIndependents[],
                                                   fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents;
    (void)dependencyKinds, (void)nDependencies;
    return not_provided(instance, "fmi3GetVariableDependencies", "not provided "
                        "(providesPerElementDependencies = false; the modelDescription lists the dependencies)");
}

/* ------------------------------------------------------------------------------------------- clocks */

#if FMI3_CLOCKS
static int clock_index(fmi3ValueReference vr) {
    return vr == VR_IN_CLOCK ? 0 : vr == VR_OUT_CLOCK ? 1 : -1;
}
#endif

/* Check the value references of a clock function; 0 if they are all clocks (else logged). */
static int not_clocks(Instance3 *w, const char *function, const fmi3ValueReference vr[], size_t nvr,
                      const void *values) {
    size_t i;
    if (nvr == 0) return 0;
    if (!vr || !values) {
        fail(w, function, !vr ? "valueReferences must not be NULL" : "the value array must not be NULL");
        return 1;
    }
    for (i = 0; i < nvr; i++) {
#if FMI3_CLOCKS
        if (clock_index(vr[i]) >= 0) continue;
#endif
        snprintf(w->msg, sizeof w->msg, "%s: value reference %u is not a clock of this FMU%s; nothing was done",
                 function, (unsigned)vr[i], FMI3_CLOCKS ? " (inClock, outClock)" : " (it has none: build with --clocks)");
        log3(w, fmi3Error, w->msg);
        return 1;
    }
    return 0;
}

FMI3_Export fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    fmi3Clock values[]) {
    INSTANCE(w, instance);
    if (not_clocks(w, "fmi3GetClock", vr, nvr, values)) return fmi3Error;
    if (nvr == 0) return fmi3OK;
    return fail(w, "fmi3GetClock", "inClock and outClock are input clocks: the importer sets them (fmi3SetClock)");
}

FMI3_Export fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Clock values[]) {
    size_t i;
    INSTANCE(w, instance);
    if (not_clocks(w, "fmi3SetClock", vr, nvr, values)) return fmi3Error;
    if (nvr > 0 && (!w->event_mode_used || w->mode != M_EVENT || fracimp_instance_data(w->inner)->phase != P_STEP))
        return fail(w, "fmi3SetClock", "clocks are set only in Event Mode (eventModeUsed = true); nothing was done");
#if FMI3_CLOCKS
    for (i = 0; i < nvr; i++) w->active[clock_index(vr[i])] = values[i] ? 1 : 0;
#else
    (void)i;
#endif
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                              fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    size_t i;
    INSTANCE(w, instance);
    if (not_clocks(w, "fmi3GetIntervalDecimal", vr, nvr, intervals)) return fmi3Error;
    if (nvr > 0 && !qualifiers) return fail(w, "fmi3GetIntervalDecimal", "qualifiers must not be NULL");
    for (i = 0; i < nvr; i++) {
#if FMI3_CLOCKS
        intervals[i] = clock_index(vr[i]) == 0 ? INPUT_PERIOD : FAST_PERIOD;
#endif
        qualifiers[i] = fmi3IntervalUnchanged;
    }
    return fmi3OK;
}

FMI3_Export fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                           fmi3Float64 shifts[]) {
    size_t i;
    INSTANCE(w, instance);
    if (not_clocks(w, "fmi3GetShiftDecimal", vr, nvr, shifts)) return fmi3Error;
    for (i = 0; i < nvr; i++) shifts[i] = 0.0;
    return fmi3OK;
}

#define CONSTANT_CLOCKS "the clocks are periodic with constant intervals (intervalDecimal) and no shift"

FMI3_Export fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                               fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                               fmi3IntervalQualifier qualifiers[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions, (void)qualifiers;
    return not_provided(instance, "fmi3GetIntervalFraction", "not provided: " CONSTANT_CLOCKS);
}

FMI3_Export fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                            fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return not_provided(instance, "fmi3GetShiftFraction", "not provided: " CONSTANT_CLOCKS);
}

FMI3_Export fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                              const fmi3Float64 intervals[]) {
    (void)vr, (void)nvr, (void)intervals;
    return not_provided(instance, "fmi3SetIntervalDecimal", "not allowed: " CONSTANT_CLOCKS);
}

FMI3_Export fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                               const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return not_provided(instance, "fmi3SetIntervalFraction", "not allowed: " CONSTANT_CLOCKS);
}

FMI3_Export fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                           const fmi3Float64 shifts[]) {
    (void)vr, (void)nvr, (void)shifts;
    return not_provided(instance, "fmi3SetShiftDecimal", "not allowed: " CONSTANT_CLOCKS);
}

FMI3_Export fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                            const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)nvr, (void)counters, (void)resolutions;
    return not_provided(instance, "fmi3SetShiftFraction", "not allowed: " CONSTANT_CLOCKS);
}

FMI3_Export fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return not_provided(instance, "fmi3EvaluateDiscreteStates", "not provided (providesEvaluateDiscreteStates = false)");
}

/* The clocked ticks of an event: the input partition first, then the output partition. */
FMI3_Export fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                                fmi3Boolean *terminateSimulation,
                                                fmi3Boolean *nominalsOfContinuousStatesChanged,
                                                fmi3Boolean *valuesOfContinuousStatesChanged,
                                                fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    ModelData *d;
    INSTANCE(w, instance);
    if (!discreteStatesNeedUpdate || !terminateSimulation || !nominalsOfContinuousStatesChanged
        || !valuesOfContinuousStatesChanged || !nextEventTimeDefined || !nextEventTime)
        return fail(w, "fmi3UpdateDiscreteStates", "none of the output arguments may be NULL");
    d = fracimp_instance_data(w->inner);
    if (d->phase != P_STEP || w->mode != M_EVENT) {
        snprintf(w->msg, sizeof w->msg, "fmi3UpdateDiscreteStates: allowed only in Event Mode");
        return keep(w, d);
    }
    if (d->kept) {
        snprintf(w->msg, sizeof w->msg, "fmi3UpdateDiscreteStates: refused because of an earlier error: %s",
                 d->error);
        log3(w, fmi3Error, w->msg);
        return fmi3Error;
    }
#if FMI3_CLOCKS
    {
        /* the ticks are due on their grids: inClock at t0 + j INPUT_PERIOD, outClock's next (its counter)
         * at t0 + is[0] FAST_PERIOD, within TICK_TOL fast ticks; otherwise nothing is done */
        const double t = d->t_next, j = floor((t - d->t0) / INPUT_PERIOD + 0.5);
        const double due = d->t0 + (double)d->is[0] * FAST_PERIOD;
        const char *which = NULL;
        double when = 0.0;
        if (w->active[0] && fabs(t - (d->t0 + j * INPUT_PERIOD)) > TICK_TOL * FAST_PERIOD)
            which = "inClock", when = d->t0 + j * INPUT_PERIOD;
        else if (w->active[1] && fabs(t - due) > TICK_TOL * FAST_PERIOD)
            which = "outClock", when = due;
        if (which) {
            snprintf(w->msg, sizeof w->msg, "fmi3UpdateDiscreteStates: %s ticked at t = %.17g s, off its grid "
                     "(its tick is due at t = %.17g s; intervals %.17g s and %.17g s from t0 = %.17g s); nothing "
                     "was done", which, t, when, INPUT_PERIOD, FAST_PERIOD, d->t0);
            log3(w, fmi3Error, w->msg);
            w->active[0] = w->active[1] = 0;
            return fmi3Error;
        }
    }
    if (w->active[0]) {
        memcpy(d->held, d->inputs, sizeof d->held);
        d->sampled = 1;
    }
    if (w->active[1]) {
        size_t i;
        fracimp_tick(d, d->sampled, d->held, d->outputs);
        d->sampled = 0;
        d->is[0] += 1;
        for (i = 0; i < fracimp_n_variables; i++) {
            const VarInfo *v = &fracimp_variables[i];
            if (v->kind == K_OUTPUT && !isfinite(d->outputs[v->index])) {
                snprintf(w->msg, sizeof w->msg, "fmi3UpdateDiscreteStates: output %s became %.17g at the outClock "
                         "tick %ld: the model diverged (unstable loop or filter)", v->name, d->outputs[v->index],
                         (long)(d->is[0] - 1));
                return keep(w, d);
            }
        }
    }
#endif
    w->active[0] = w->active[1] = 0;
    *discreteStatesNeedUpdate = fmi3False;
    *terminateSimulation = fmi3False;
    *nominalsOfContinuousStatesChanged = fmi3False;
    *valuesOfContinuousStatesChanged = fmi3False;
    *nextEventTimeDefined = fmi3False;
    *nextEventTime = 0.0;
    return fmi3OK;
}

/* ------------------------------------------------------------------------------------------- steps */

FMI3_Export fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                                  fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                  fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                                  fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    ModelData *d;
    fmi3Status status;
    const double t = currentCommunicationPoint, h = communicationStepSize;
    INSTANCE(w, instance);
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return fail(w, "fmi3DoStep", "none of the output arguments may be NULL; the step was not taken");
    d = fracimp_instance_data(w->inner);
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = d->t_next;
    if (d->phase == P_STEP && w->mode == M_EVENT)
        return fail(w, "fmi3DoStep", "called in Event Mode; call fmi3EnterStepMode first; the step was not taken");
#if FMI3_CLOCKS
    if (w->event_mode_used && d->phase == P_STEP && !d->kept) {
        /* clocked: the ticks happened in Event Mode; the step advances time with the outputs held */
        const double max_h = (double)MAX_TICKS_PER_STEP * FAST_PERIOD;
        const char *why = NULL;
        if (!isfinite(t)) why = "the time t must be finite";
        else if (!(h > 0.0 && h <= max_h)) why = "h is outside the allowed range (0, MAX_TICKS_PER_STEP fast ticks]";
        else if (fabs(t - d->t_next) > TICK_TOL * FAST_PERIOD) why = "the step must start where the last one ended";
        if (why) {
            snprintf(w->msg, sizeof w->msg, "fmi3DoStep(t = %.17g s, h = %.17g s): %s (the instance is at t = "
                     "%.17g s; h at most %.17g s); the step was not taken", t, h, why, d->t_next, max_h);
            log3(w, fmi3Error, w->msg);
            return fmi3Error;
        }
        d->t_next = t + h;
        d->h_prev = h;
        *lastSuccessfulTime = d->t_next;
        return fmi3OK;
    }
#endif
    status = (fmi3Status)fmi2DoStep(w->inner, t, h, noSetFMUStatePriorToCurrentPoint);
    *lastSuccessfulTime = d->t_next;
    return status;
}

FMI3_Export fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                                  fmi3Float64 activationTime) {
    (void)clockReference, (void)activationTime;
    return not_provided(instance, "fmi3ActivateModelPartition", "a Scheduled Execution function: " MODEL_NAME
                        " is a co-simulation FMU");
}

FMI3_Export fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                                const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr, (void)nvr, (void)orders, (void)values, (void)nValues;
    return not_provided(instance, "fmi3GetOutputDerivatives", "not provided (maxOutputDerivativeOrder = 0)");
}

FMI3_Export fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                                    size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                                    const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                                    size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    return not_provided(instance, "fmi3GetDirectionalDerivative", "not provided (providesDirectionalDerivatives = false)");
}

FMI3_Export fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                                size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                                const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                                size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    return not_provided(instance, "fmi3GetAdjointDerivative", "not provided (providesAdjointDerivatives = false)");
}

/* ------------------------------------------------------------------------- FMU states (whole, exact) */

FMI3_Export fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    INSTANCE(w, instance);
    return (fmi3Status)fmi2GetFMUstate(w->inner, FMUState);
}

FMI3_Export fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    INSTANCE(w, instance);
    return (fmi3Status)fmi2SetFMUstate(w->inner, FMUState);
}

FMI3_Export fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    INSTANCE(w, instance);
    return (fmi3Status)fmi2FreeFMUstate(w->inner, FMUState);
}

FMI3_Export fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    INSTANCE(w, instance);
    return (fmi3Status)fmi2SerializedFMUstateSize(w->inner, FMUState, size);
}

FMI3_Export fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                             size_t size) {
    INSTANCE(w, instance);
    return (fmi3Status)fmi2SerializeFMUstate(w->inner, FMUState, (fmi2Byte *)serializedState, size);
}

FMI3_Export fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                               fmi3FMUState *FMUState) {
    INSTANCE(w, instance);
    return (fmi3Status)fmi2DeSerializeFMUstate(w->inner, (const fmi2Byte *)serializedState, size, FMUState);
}

/* ------------------------------------------------------------------- Model Exchange (not this FMU) */

FMI3_Export fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return MODEL_EXCHANGE_ONLY("fmi3EnterContinuousTimeMode");
}

FMI3_Export fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                                   fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    return MODEL_EXCHANGE_ONLY("fmi3CompletedIntegratorStep");
}

FMI3_Export fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return MODEL_EXCHANGE_ONLY("fmi3SetTime");
}

FMI3_Export fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                               size_t nContinuousStates) {
    (void)continuousStates, (void)nContinuousStates;
    return MODEL_EXCHANGE_ONLY("fmi3SetContinuousStates");
}

FMI3_Export fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                                         size_t nContinuousStates) {
    (void)derivatives, (void)nContinuousStates;
    return MODEL_EXCHANGE_ONLY("fmi3GetContinuousStateDerivatives");
}

FMI3_Export fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                              size_t nEventIndicators) {
    (void)eventIndicators, (void)nEventIndicators;
    return MODEL_EXCHANGE_ONLY("fmi3GetEventIndicators");
}

FMI3_Export fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                               size_t nContinuousStates) {
    (void)continuousStates, (void)nContinuousStates;
    return MODEL_EXCHANGE_ONLY("fmi3GetContinuousStates");
}

FMI3_Export fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                                         size_t nContinuousStates) {
    (void)nominals, (void)nContinuousStates;
    return MODEL_EXCHANGE_ONLY("fmi3GetNominalsOfContinuousStates");
}

FMI3_Export fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators;
    return MODEL_EXCHANGE_ONLY("fmi3GetNumberOfEventIndicators");
}

FMI3_Export fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates;
    return MODEL_EXCHANGE_ONLY("fmi3GetNumberOfContinuousStates");
}
