/* A sampled two-rate filter as an FMI 3.0 Co-Simulation FMU, for the master's and the checker's tests.
 *
 * Input partition (every T_IN = 1 ms): x_held = u.
 * Output partition (every DT = T_IN / RATIO = 0.5 ms): if on, z = a z + (1 - a) x_held; y = z + w; n += 1.
 * y and n are 0 until the first output tick.
 * When both run at one instant, the input partition runs first.
 *
 * Built with -DCLOCKED (hasEventMode="true", time-based input clocks inClock and outClock, u clocked by
 * inClock, y and n by outClock): with eventModeUsed the importer ticks the clocks in Event Mode and
 * fmi3DoStep only advances time; without it, and always in the plain build, fmi3DoStep runs the ticks
 * itself on the grid t0 + k DT (the tick rule of the project's FMI 2.0 FMUs: k_end = max(k_next,
 * ceil((t + h - t0) / DT - 1e-3))).
 *
 * -DWITH_STOP: the FMU ends the simulation at t = STOP_AT (terminateSimulation from fmi3UpdateDiscreteStates
 * in Event Mode, from fmi3DoStep without it). -DDEFECT_RESTLESS: fmi3UpdateDiscreteStates always asks for
 * another update (an FMU whose events never settle). -DWITH_STEP_EVENT (with eventModeUsed): a step ending
 * at STEP_EVENT_AT + j STEP_EVENT_EVERY (0.25 ms + j 2 ms, between clock ticks) returns eventHandlingNeeded,
 * and an Event Mode before the next step adds STEP_EVENT_MARK = 100 to n (the next step forgets it).
 * -DDEFECT_EARLY: from t = STOP_AT on, fmi3DoStep says it returned early, whether allowed or not (a defect).
 * -DDEFECT_STATE: the FMU state (fmi3GetFMUState, serialized too) loses the filter state z (a defect).
 * -DDEFECT_RESET: fmi3Reset keeps the filter state z (a defect); -DDEFECT_EVENT_RESET: only with eventModeUsed.
 * -DDEFECT_SHARED: the filter state of fmi3DoStep's ticks is one for all instances (a defect).
 * -DDEFECT_FIXED_STEP: fmi3DoStep refuses every step size but DT, though the FMU says it handles variable ones.
 * -DWITH_ARRAY: array variables (FMI 3.0 §2.4.7.8): the structural parameter k = 3 (fixed), the input g
 * with k elements (start "1 2 3"; clocked by inClock in the clocked build) and the output gy with 2
 * (clocked by outClock), as in sample.h; -DDEFECT_ARRAY_STATE: the FMU state loses gy[1] (a defect).
 * -DDEFECT_ORDER: fmi3DoStep runs in Initialization Mode too (a defect). -DDEFECT_LAX: w accepts NaN and inf.
 * -DDEFECT_HANG: fmi3DoStep with a NaN step size never returns (a defect). -DDEFECT_CRASH: fmi3Reset crashes.
 * -DDEFECT_STUCK: fmi3DoStep never returns from t = 1 ms on (a defect).
 * -DDEFECT_NO_EXPORT: the binary does not export fmi3GetOutputDerivatives (a defect).
 * -DDEFECT_FEEDTHROUGH: setting w moves y at once (y = z + w), direct feedthrough (a defect where the
 * modelDescription declares y independent of w).
 * -DDEFECT_TICKS: without eventModeUsed, fmi3DoStep runs one output tick per step whatever its size (ticks
 * that follow the step: a defect of the tick contract).
 * -DDEFECT_CLOCKED_SET: with eventModeUsed, u is accepted in Step Mode too (beyond the standard).
 * -DDEFECT_INACTIVE_SET: with eventModeUsed, u is accepted in an Event Mode where inClock is not active
 * (beyond the standard).
 * -DDEFECT_EVENT_LAX: in Event Mode, u and w accept NaN and inf (beyond the standard).
 * -DDEFECT_EVENT_GAP: with eventModeUsed, fmi3DoStep accepts a step that does not start where the last ended.
 */

#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "sample.h"

#ifndef MODEL_GUID
#error MODEL_GUID must be defined
#endif

#define STOP_AT 5e-3
#define STEP_EVENT_EVERY 2e-3
#define STEP_EVENT_AT 2.5e-4
#define STEP_EVENT_MARK 100

enum { VR_TIME = 0, VR_IN_CLOCK = 1, VR_OUT_CLOCK = 2, VR_U = 10, VR_Y = 11, VR_N = 12, VR_W = 13, VR_ON = 14,
       VR_A = 20, VR_K = 30, VR_G = 31, VR_GY = 32 };

#ifdef WITH_ARRAY
#define HAS_ARRAY 1
#else
#define HAS_ARRAY 0
#endif

typedef enum { INSTANTIATED, INITIALIZATION, EVENT, STEP, TERMINATED } Mode;

#ifdef DEFECT_SHARED
static double shared_z;
#endif

typedef struct {
    fmi3LogMessageCallback log;
    fmi3InstanceEnvironment env;
    fmi3Boolean logging;
    int event_mode_used;
    Mode mode;
    Sample s;
    int in_active, out_active, intervals_asked[2], step_event;
} Inst;

static void logf_(Inst *m, fmi3Status status, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    if (!m->log) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    m->log(m->env, status, status == fmi3OK ? "logAll" : "logStatusError", buf);
}

static void reset_values(Inst *m) {
    m->mode = INSTANTIATED;
    sample_reset(&m->s);
    m->in_active = m->out_active = m->step_event = 0;
    m->intervals_asked[0] = m->intervals_asked[1] = 0;
}

static int clocked(fmi3ValueReference vr) {
#ifdef CLOCKED
    return vr == VR_U || vr == VR_Y || vr == VR_N || (HAS_ARRAY && (vr == VR_G || vr == VR_GY));
#else
    (void)vr;
    return 0;
#endif
}

#define INST Inst *m = (Inst *)instance; if (!m) return fmi3Error

static fmi3Status refuse(Inst *m, const char *call) {
    logf_(m, fmi3Error, "%s is not supported by this FMU", call);
    return fmi3Error;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    INST;
    (void)nCategories; (void)categories;
    m->logging = loggingOn;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", "Model Exchange is not supported");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    Inst *m;
    (void)instanceName; (void)resourcePath; (void)visible; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    if (!instantiationToken || strcmp(instantiationToken, MODEL_GUID) != 0) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                                   "instantiationToken does not match " MODEL_GUID);
        return NULL;
    }
#ifndef CLOCKED
    if (eventModeUsed) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                                   "eventModeUsed: this FMU has no Event Mode (hasEventMode is false)");
        return NULL;
    }
#endif
    m = calloc(1, sizeof *m);
    if (!m) return NULL;
    m->log = logMessage;
    m->env = instanceEnvironment;
    m->logging = loggingOn;
    m->event_mode_used = eventModeUsed ? 1 : 0;
    reset_values(m);
    return m;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                               "Scheduled Execution is not supported");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { free(instance); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    INST;
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    if (m->mode != INSTANTIATED) {
        logf_(m, fmi3Error, "fmi3EnterInitializationMode: only after instantiation or reset");
        return fmi3Error;
    }
    m->s.t0 = m->s.time = startTime;
    m->mode = INITIALIZATION;
#ifdef DEFECT_SHARED
    shared_z = m->s.z;
#endif
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    INST;
    if (m->mode != INITIALIZATION) {
        logf_(m, fmi3Error, "fmi3ExitInitializationMode: not in Initialization Mode");
        return fmi3Error;
    }
    m->mode = m->event_mode_used ? EVENT : STEP;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    INST;
    if (!m->event_mode_used || m->mode != STEP) {
        logf_(m, fmi3Error, "fmi3EnterEventMode: only in Step Mode of an instance with eventModeUsed");
        return fmi3Error;
    }
    m->mode = EVENT;
    return fmi3OK;
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    INST;
    m->mode = TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    INST;
#ifdef DEFECT_CRASH
    raise(SIGSEGV);
#endif
#if defined(DEFECT_RESET) || defined(DEFECT_EVENT_RESET)
    {
        double z = m->s.z; /* the filter state survives the reset */
        reset_values(m);
#ifdef DEFECT_EVENT_RESET
        if (m->event_mode_used)
#endif
            m->s.z = z;
    }
#else
    reset_values(m);
#endif
    return fmi3OK;
}

/* The number of values of a variable: its elements for an array, else 1 (unknown ones too). */
static size_t n_values(fmi3ValueReference vr) {
    return HAS_ARRAY && vr == VR_G ? N_G : HAS_ARRAY && vr == VR_GY ? N_GY : 1;
}

/* Value e of a variable as a double (the getter of each type converts). */
static fmi3Status get_value(Inst *m, fmi3ValueReference vr, size_t e, char type, double *v) {
    if (HAS_ARRAY && vr == VR_G && type == 'F') { *v = m->s.g[e]; return fmi3OK; }
    if (HAS_ARRAY && vr == VR_GY && type == 'F') { *v = m->s.gy[e]; return fmi3OK; }
    switch (vr) {
    case VR_TIME: if (type == 'F') { *v = m->s.time; return fmi3OK; } break;
    case VR_U: if (type == 'F') { *v = m->s.u; return fmi3OK; } break;
    case VR_Y: if (type == 'F') { *v = m->s.y; return fmi3OK; } break;
    case VR_W: if (type == 'F') { *v = m->s.w; return fmi3OK; } break;
    case VR_A: if (type == 'F') { *v = m->s.a; return fmi3OK; } break;
    case VR_N: if (type == 'I') { *v = m->s.n; return fmi3OK; } break;
    case VR_ON: if (type == 'B') { *v = m->s.on; return fmi3OK; } break;
    default: break;
    }
    logf_(m, fmi3Error, "valueReference %u: no %s variable", vr,
          type == 'F' ? "Float64" : type == 'I' ? "Int32" : "Boolean");
    return fmi3Error;
}

/* Checks a value for vr without applying it. */
static fmi3Status check_value(Inst *m, fmi3ValueReference vr, char type, double v) {
    if (m->mode == TERMINATED) {
        logf_(m, fmi3Error, "valueReference %u: set after fmi3Terminate", vr);
        return fmi3Error;
    }
    if ((type == 'F' && vr != VR_U && vr != VR_W && vr != VR_A && !(HAS_ARRAY && vr == VR_G))
        || (type == 'B' && vr != VR_ON) || type == 'I') {
        logf_(m, fmi3Error, "valueReference %u: no settable %s variable", vr,
              type == 'F' ? "Float64" : type == 'I' ? "Int32" : "Boolean");
        return fmi3Error;
    }
    if (vr == VR_A && (m->mode != INSTANTIATED && m->mode != INITIALIZATION)) {
        logf_(m, fmi3Error, "a: a fixed parameter, settable only before fmi3ExitInitializationMode");
        return fmi3Error;
    }
    if (vr == VR_A && !(v >= 0.0 && v < 1.0)) {
        logf_(m, fmi3Error, "a = %g: must be in [0, 1)", v);
        return fmi3Error;
    }
#ifdef DEFECT_LAX
    if (type == 'F' && !isfinite(v) && vr != VR_W) {
#elif defined(DEFECT_EVENT_LAX)
    if (type == 'F' && !isfinite(v) && (vr == VR_A || m->mode != EVENT)) {
#else
    if (type == 'F' && !isfinite(v)) {
#endif
        logf_(m, fmi3Error, "valueReference %u: %g is not finite", vr, v);
        return fmi3Error;
    }
#ifdef DEFECT_CLOCKED_SET
    if (clocked(vr) && m->event_mode_used && m->mode == EVENT && !m->in_active) {
#elif defined(DEFECT_INACTIVE_SET)
    if (clocked(vr) && m->event_mode_used && m->mode != EVENT) {
#else
    if (clocked(vr) && m->event_mode_used && !(m->mode == EVENT && m->in_active)) {
#endif
        logf_(m, fmi3Error, "%s: clocked by inClock, settable only in Event Mode while inClock is active",
              vr == VR_U ? "u" : "g");
        return fmi3Error;
    }
    return fmi3OK;
}

static void apply_value(Inst *m, fmi3ValueReference vr, size_t e, double v) {
    if (HAS_ARRAY && vr == VR_G) m->s.g[e] = v;
    else if (vr == VR_U) m->s.u = v;
#ifdef DEFECT_FEEDTHROUGH
    else if (vr == VR_W) m->s.w = v, m->s.y = m->s.z + v;
#else
    else if (vr == VR_W) m->s.w = v;
#endif
    else if (vr == VR_A) m->s.a = v;
    else if (vr == VR_ON) m->s.on = v != 0.0;
}

/* 1 (logged) unless nValues is the number of values of the value references (arrays: their elements). */
static int short_arrays(Inst *m, const char *function, const fmi3ValueReference vr[], size_t nvr,
                        const void *values, size_t nValues) {
    size_t i, n = 0;
    if (!nvr) return 0;
    if (!vr || !values) {
        logf_(m, fmi3Error, "%s: NULL arrays", function);
        return 1;
    }
    for (i = 0; i < nvr; i++) n += n_values(vr[i]);
    if (nValues != n) {
        logf_(m, fmi3Error, "%s: nValues = %zu, but the value references have %zu values", function, nValues, n);
        return 1;
    }
    return 0;
}

#define GETTER(NAME, CTYPE, TAG)                                                                              \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, CTYPE values[],         \
                    size_t nValues) {                                                                         \
        size_t i, e, j = 0;                                                                                   \
        double v;                                                                                             \
        INST;                                                                                                 \
        if (short_arrays(m, #NAME, vr, nvr, values, nValues)) return fmi3Error;                               \
        for (i = 0; i < nvr; i++)                                                                             \
            for (e = 0; e < n_values(vr[i]); e++) {                                                           \
                if (get_value(m, vr[i], e, TAG, &v) != fmi3OK) return fmi3Error;                              \
                values[j++] = (CTYPE)v;                                                                       \
            }                                                                                                 \
        return fmi3OK;                                                                                        \
    }

#define SETTER(NAME, CTYPE, TAG)                                                                              \
    fmi3Status NAME(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const CTYPE values[],   \
                    size_t nValues) {                                                                         \
        size_t i, e, j = 0;                                                                                   \
        INST;                                                                                                 \
        if (short_arrays(m, #NAME, vr, nvr, values, nValues)) return fmi3Error;                               \
        for (i = 0; i < nvr; i++)                                                                             \
            for (e = 0; e < n_values(vr[i]); e++)                                                             \
                if (check_value(m, vr[i], TAG, (double)values[j++]) != fmi3OK) return fmi3Error;              \
        for (i = 0, j = 0; i < nvr; i++)                                                                      \
            for (e = 0; e < n_values(vr[i]); e++) apply_value(m, vr[i], e, (double)values[j++]);              \
        return fmi3OK;                                                                                        \
    }

#define UNSUPPORTED_TYPE(TYPE, CTYPE)                                                                         \
    fmi3Status fmi3Get##TYPE(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, CTYPE values[], \
                             size_t nValues) {                                                                \
        INST;                                                                                                 \
        (void)vr; (void)values; (void)nValues;                                                                \
        if (!nvr) return fmi3OK;                                                                              \
        logf_(m, fmi3Error, "fmi3Get" #TYPE ": this FMU has no " #TYPE " variables");                         \
        return fmi3Error;                                                                                     \
    }                                                                                                         \
    fmi3Status fmi3Set##TYPE(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,                \
                             const CTYPE values[], size_t nValues) {                                          \
        INST;                                                                                                 \
        (void)vr; (void)values; (void)nValues;                                                                \
        if (!nvr) return fmi3OK;                                                                              \
        logf_(m, fmi3Error, "fmi3Set" #TYPE ": this FMU has no " #TYPE " variables");                         \
        return fmi3Error;                                                                                     \
    }

GETTER(fmi3GetFloat64, fmi3Float64, 'F')
SETTER(fmi3SetFloat64, fmi3Float64, 'F')
GETTER(fmi3GetInt32, fmi3Int32, 'I')
SETTER(fmi3SetInt32, fmi3Int32, 'I')
GETTER(fmi3GetBoolean, fmi3Boolean, 'B')
SETTER(fmi3SetBoolean, fmi3Boolean, 'B')
UNSUPPORTED_TYPE(Float32, fmi3Float32)
UNSUPPORTED_TYPE(Int8, fmi3Int8)
UNSUPPORTED_TYPE(UInt8, fmi3UInt8)
UNSUPPORTED_TYPE(Int16, fmi3Int16)
UNSUPPORTED_TYPE(UInt16, fmi3UInt16)
UNSUPPORTED_TYPE(UInt32, fmi3UInt32)
UNSUPPORTED_TYPE(Int64, fmi3Int64)
#ifdef WITH_ARRAY
fmi3Status fmi3GetUInt64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3UInt64 values[],
                         size_t nValues) {
    size_t i;
    INST;
    if (short_arrays(m, "fmi3GetUInt64", vr, nvr, values, nValues)) return fmi3Error;
    for (i = 0; i < nvr; i++) {
        if (vr[i] != VR_K) {
            logf_(m, fmi3Error, "valueReference %u: no UInt64 variable", vr[i]);
            return fmi3Error;
        }
        values[i] = N_G;
    }
    return fmi3OK;
}

fmi3Status fmi3SetUInt64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3UInt64 values[],
                         size_t nValues) {
    INST;
    (void)vr; (void)values; (void)nValues;
    if (!nvr) return fmi3OK;
    logf_(m, fmi3Error, "fmi3SetUInt64: k is a fixed structural parameter (3), set by no importer");
    return fmi3Error;
}
#else
UNSUPPORTED_TYPE(UInt64, fmi3UInt64)
#endif
UNSUPPORTED_TYPE(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t valueSizes[],
                         fmi3Binary values[], size_t nValues) {
    INST;
    (void)vr; (void)nvr; (void)valueSizes; (void)values; (void)nValues;
    return refuse(m, "fmi3GetBinary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    INST;
    (void)vr; (void)nvr; (void)valueSizes; (void)values; (void)nValues;
    return refuse(m, "fmi3SetBinary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    INST;
    (void)vr; (void)nvr; (void)values;
    return refuse(m, "fmi3GetClock (this FMU has input clocks only)");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    INST;
#ifndef CLOCKED
    (void)vr; (void)nvr; (void)values;
    return refuse(m, "fmi3SetClock (this FMU has no clocks)");
#else
    size_t i;
    if (m->mode != EVENT) {
        logf_(m, fmi3Error, "fmi3SetClock: only in Event Mode");
        return fmi3Error;
    }
    if (nvr && (!vr || !values)) {
        logf_(m, fmi3Error, "fmi3SetClock: NULL arrays");
        return fmi3Error;
    }
    for (i = 0; i < nvr; i++)
        if (vr[i] != VR_IN_CLOCK && vr[i] != VR_OUT_CLOCK) {
            logf_(m, fmi3Error, "fmi3SetClock: valueReference %u is not a clock", vr[i]);
            return fmi3Error;
        }
    for (i = 0; i < nvr; i++) {
        if (vr[i] == VR_IN_CLOCK) m->in_active = values[i] ? 1 : 0;
        else m->out_active = values[i] ? 1 : 0;
    }
    return fmi3OK;
#endif
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    INST;
    (void)valueReference; (void)nDependencies;
    return refuse(m, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    INST;
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents;
    (void)dependencyKinds; (void)nDependencies;
    return refuse(m, "fmi3GetVariableDependencies");
}

/* The FMU state: the mode and the model (the clocks' activations are not part of it). */
typedef struct {
    Mode mode;
    Sample s;
} State;

static void save(const Inst *m, State *st) {
    st->mode = m->mode;
    st->s = m->s;
#ifdef DEFECT_STATE
    st->s.z = 0.0; /* the filter state is lost: restoring it changes the outputs */
#endif
#ifdef DEFECT_ARRAY_STATE
    st->s.gy[1] = 0.0; /* one element of the array state is lost */
#endif
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    INST;
    if (!FMUState) {
        logf_(m, fmi3Error, "fmi3GetFMUState: NULL FMUState");
        return fmi3Error;
    }
    if (!*FMUState && !(*FMUState = malloc(sizeof(State)))) return fmi3Error;
    save(m, (State *)*FMUState);
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    const State *st = (const State *)FMUState;
    INST;
    if (!st) {
        logf_(m, fmi3Error, "fmi3SetFMUState: NULL FMUState");
        return fmi3Error;
    }
    m->mode = st->mode;
    m->s = st->s;
#ifdef DEFECT_SHARED
    shared_z = m->s.z;
#endif
    m->in_active = m->out_active = m->step_event = 0;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    INST;
    if (FMUState) {
        free(*FMUState);
        *FMUState = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    INST;
    (void)FMUState;
    if (!size) return refuse(m, "fmi3SerializedFMUStateSize with a NULL size");
    *size = sizeof(State);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size) {
    INST;
    if (!FMUState || !serializedState || size < sizeof(State)) {
        logf_(m, fmi3Error, "fmi3SerializeFMUState: NULL state or buffer, or size %zu < %zu", size, sizeof(State));
        return fmi3Error;
    }
    memcpy(serializedState, FMUState, sizeof(State));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState) {
    State st;
    INST;
    if (!serializedState || !FMUState || size != sizeof(State)) {
        logf_(m, fmi3Error, "fmi3DeserializeFMUState: %zu bytes, not a state of this FMU (%zu bytes)", size,
              sizeof(State));
        return fmi3Error;
    }
    memcpy(&st, serializedState, sizeof st);
    if ((int)st.mode < INSTANTIATED || (int)st.mode > TERMINATED || !isfinite(st.s.time) || !isfinite(st.s.z)) {
        logf_(m, fmi3Error, "fmi3DeserializeFMUState: not a state of this FMU");
        return fmi3Error;
    }
    if (!*FMUState && !(*FMUState = malloc(sizeof(State)))) return fmi3Error;
    *(State *)*FMUState = st;
    return fmi3OK;
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    INST;
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    return refuse(m, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    INST;
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity;
    (void)nSensitivity;
    return refuse(m, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    INST;
    return refuse(m, "fmi3EnterConfigurationMode");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    INST;
    return refuse(m, "fmi3ExitConfigurationMode");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    INST;
#ifndef CLOCKED
    (void)vr; (void)nvr; (void)intervals; (void)qualifiers;
    return refuse(m, "fmi3GetIntervalDecimal (this FMU has no clocks)");
#else
    size_t i;
    if (m->mode == INSTANTIATED || m->mode == TERMINATED) {
        logf_(m, fmi3Error, "fmi3GetIntervalDecimal: only after fmi3EnterInitializationMode");
        return fmi3Error;
    }
    for (i = 0; i < nvr; i++)
        if (vr[i] != VR_IN_CLOCK && vr[i] != VR_OUT_CLOCK) {
            logf_(m, fmi3Error, "fmi3GetIntervalDecimal: valueReference %u is not a clock", vr[i]);
            return fmi3Error;
        }
    for (i = 0; i < nvr; i++) {
        int j = vr[i] == VR_IN_CLOCK ? 0 : 1;
        intervals[i] = j == 0 ? T_IN : DT;
        qualifiers[i] = m->intervals_asked[j] ? fmi3IntervalUnchanged : fmi3IntervalChanged;
        m->intervals_asked[j] = 1;
    }
    return fmi3OK;
#endif
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    INST;
    (void)vr; (void)nvr; (void)counters; (void)resolutions; (void)qualifiers;
    return refuse(m, "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[]) {
    size_t i;
    INST;
    (void)vr;
    for (i = 0; i < nvr; i++) shifts[i] = 0.0;
    return fmi3OK;
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    INST;
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return refuse(m, "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[]) {
    INST;
    (void)vr; (void)nvr; (void)intervals;
    return refuse(m, "fmi3SetIntervalDecimal (the clocks' intervals are constant)");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    INST;
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return refuse(m, "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    INST;
    (void)vr; (void)nvr; (void)shifts;
    return refuse(m, "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    INST;
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return refuse(m, "fmi3SetShiftFraction");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    INST;
    return refuse(m, "fmi3EvaluateDiscreteStates");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    INST;
    if (m->mode != EVENT) {
        logf_(m, fmi3Error, "fmi3UpdateDiscreteStates: only in Event Mode");
        return fmi3Error;
    }
    if (m->in_active) input_partition(&m->s);
    if (m->out_active) output_partition(&m->s);
    if (m->step_event) m->s.n += STEP_EVENT_MARK;
    m->in_active = m->out_active = m->step_event = 0;
#ifdef DEFECT_RESTLESS
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3True;
#else
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
#endif
#ifdef WITH_STOP
    if (terminateSimulation) *terminateSimulation = m->s.time >= STOP_AT - TICK_TOL * DT;
#else
    if (terminateSimulation) *terminateSimulation = fmi3False;
#endif
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) *valuesOfContinuousStatesChanged = fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;
    if (nextEventTime) *nextEventTime = 0.0;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    INST;
    return refuse(m, "fmi3EnterContinuousTimeMode");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    INST;
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return refuse(m, "fmi3CompletedIntegratorStep");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    INST;
    (void)time;
    return refuse(m, "fmi3SetTime");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t nx) {
    INST;
    (void)x; (void)nx;
    return refuse(m, "fmi3SetContinuousStates");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[], size_t nx) {
    INST;
    (void)dx; (void)nx;
    return refuse(m, "fmi3GetContinuousStateDerivatives");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 z[], size_t nz) {
    INST;
    (void)z; (void)nz;
    return refuse(m, "fmi3GetEventIndicators");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t nx) {
    INST;
    (void)x; (void)nx;
    return refuse(m, "fmi3GetContinuousStates");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nx) {
    INST;
    (void)nominals; (void)nx;
    return refuse(m, "fmi3GetNominalsOfContinuousStates");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nz) {
    INST;
    (void)nz;
    return refuse(m, "fmi3GetNumberOfEventIndicators");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nx) {
    INST;
    (void)nx;
    return refuse(m, "fmi3GetNumberOfContinuousStates");
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    INST;
    if (m->mode != EVENT) {
        logf_(m, fmi3Error, "fmi3EnterStepMode: only in Event Mode");
        return fmi3Error;
    }
    m->in_active = m->out_active = 0;
    m->mode = STEP;
    return fmi3OK;
}

#ifndef DEFECT_NO_EXPORT
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    INST;
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    return refuse(m, "fmi3GetOutputDerivatives");
}
#endif

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    double t = currentCommunicationPoint, h = communicationStepSize;
    INST;
    (void)noSetFMUStatePriorToCurrentPoint;
#ifdef DEFECT_ORDER
    if (m->mode != STEP && m->mode != INITIALIZATION) {
#else
    if (m->mode != STEP) {
#endif
        logf_(m, fmi3Error, "fmi3DoStep: only in Step Mode");
        return fmi3Error;
    }
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime) {
        logf_(m, fmi3Error, "fmi3DoStep: NULL output argument");
        return fmi3Error;
    }
#ifdef DEFECT_HANG
    if (isnan(h)) {
        volatile int spin = 1;
        while (spin) {
        }
    }
#endif
    if (!(isfinite(h) && h > 0.0 && h <= 1e4)) {
        logf_(m, fmi3Error, "fmi3DoStep: communicationStepSize h = %g must be in (0, 1e4] s", h);
        return fmi3Error;
    }
#ifdef DEFECT_EVENT_GAP
    if (!m->event_mode_used && fabs(t - m->s.time) > TICK_TOL * DT) {
#else
    if (fabs(t - m->s.time) > TICK_TOL * DT) {
#endif
        logf_(m, fmi3Error, "fmi3DoStep: currentCommunicationPoint %.17g s is not the instance's time %.17g s",
              t, m->s.time);
        return fmi3Error;
    }
#ifdef DEFECT_STUCK
    if (t >= 1e-3 - TICK_TOL * DT) {
        volatile int spin = 1;
        while (spin) {
        }
    }
#endif
#ifdef DEFECT_FIXED_STEP
    if (fabs(h - DT) > 1e-9 * DT) {
        logf_(m, fmi3Error, "fmi3DoStep: only h = %g s", DT);
        return fmi3Error;
    }
#endif
#ifdef DEFECT_SHARED
    m->s.z = shared_z;
#endif
#ifdef DEFECT_TICKS
    if (!m->event_mode_used) sample_ticks(&m->s, m->s.t0 + (double)m->s.k_next * DT, DT); /* one tick a step */
#else
    if (!m->event_mode_used) sample_ticks(&m->s, t, h);
#endif
#ifdef DEFECT_SHARED
    shared_z = m->s.z;
#endif
    m->s.time = t + h;
#ifdef WITH_STEP_EVENT
    m->step_event = m->event_mode_used && fmod(m->s.time - STEP_EVENT_AT + 0.25 * DT, STEP_EVENT_EVERY) < 0.5 * DT;
#endif
    *eventHandlingNeeded = m->step_event ? fmi3True : fmi3False;
#ifdef WITH_STOP
    *terminateSimulation = !m->event_mode_used && m->s.time >= STOP_AT - TICK_TOL * DT;
#else
    *terminateSimulation = fmi3False;
#endif
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = m->s.time;
#ifdef DEFECT_EARLY
    if (m->s.time >= STOP_AT - TICK_TOL * DT) {
        *earlyReturn = fmi3True;
        *lastSuccessfulTime = t + 0.5 * h;
    }
#endif
    return fmi3OK;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    INST;
    (void)clockReference; (void)activationTime;
    return refuse(m, "fmi3ActivateModelPartition");
}
