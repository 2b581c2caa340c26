/* The native loader of a fracimp-fmu FMI 3.0 pythonfmu FMU: binaries/x86_64-linux/<modelIdentifier>.so.
 *
 * pythonfmu3 0.3.4's binary (shipped beside this one as <modelIdentifier>.pythonfmu3.so) is built like
 * pythonfmu 0.7.0's (read in its fmi_functions.cpp, PySlaveInstance.cpp, PyState.hpp): it does not link
 * libpython, dereferences every pointer it is given, reads nValues elements whatever nValueReferences is,
 * calls the logger without checking it, throws a C++ exception out of every function it does not
 * implement (Float32, Int8 ... UInt32, Binary, clocks, Event Mode updates, Model Exchange: the host
 * aborts), never writes doStep's eventHandlingNeeded, earlyReturn and lastSuccessfulTime, drops the start
 * time of fmi3EnterInitializationMode, returns fmi3OK from hooks that logged an error, and after
 * fmi3Fatal keeps using the Python objects it has released. This library is what an FMI 3.0 host loads;
 * with loader_python.h (shared with loader.c, the FMI 2.0 loader, where each guarantee is explained) it
 * hands the calls pythonfmu3 implements to its binary and answers the others itself:
 *
 * - Python runtime, thread states, isolation, exit: as loader.c (a host without Python gets the recorded
 *   libpython without signal handlers; one thread state per host thread; pythonfmu3's binary loaded by
 *   absolute path, RTLD_LOCAL | RTLD_DEEPBIND; pythonfmu3's finalizePythonInterpreter run by an atexit
 *   hook before its static destructor).
 * - Arguments: every pointer is checked; Get/Set refuse nValues != nValueReferences (every variable of
 *   these FMUs is a scalar), NULL arrays (nValueReferences > 0) and NULL strings; doStep's NULL result
 *   pointers. Instantiation refuses a NULL name, eventModeUsed (the FMU has no Event Mode), a resource
 *   path that is not an existing absolute folder (or that pythonfmu3 would rewrite: "%20", "file://"),
 *   and an instantiation token other than the FMU's (<resources>/<bundle>/GUID). FMU states: each
 *   instance keeps the states it handed out and refuses any other pointer; a serialize buffer smaller
 *   than the state is refused; bytes the slave cannot read as a state are refused at deserialisation.
 * - Error statuses: pythonfmu3 gets this loader's logger: a call during which the FMU logged an error
 *   returns fmi3Error. Errors and warnings always reach the host's logger (a NULL one: stderr), other
 *   messages with logging on, in the categories the host chose (fmi3SetDebugLogging). FMI 3.0 loggers
 *   are no printf formats: messages are passed as they are.
 * - What these FMUs do not have (no Event Mode, clocks, derivatives, configuration mode, Model Exchange,
 *   Scheduled Execution, no variables of the other types) is refused with fmi3Error and a message; the
 *   instantiation functions of the other interface types return NULL.
 * - doStep: eventHandlingNeeded, earlyReturn and terminateSimulation are false; lastSuccessfulTime is
 *   t + h after a step taken, t after a refused one.
 * - Start time: the slave that pythonfmu3 builds offers itself through fastpath.py (the claims of
 *   loader_python.h); fmi3EnterInitializationMode calls its setup_experiment(startTime) first.
 * - Fatal guard: after fmi3Fatal from pythonfmu3 every call on the instance returns fmi3Error with a
 *   message, and fmi3FreeInstance frees only this loader's record.
 */
#include <stdbool.h>

#include "loader_python.h"

#define WRAPPER_SUFFIX ".pythonfmu3.so" /* pythonfmu3's binary beside this one */

/* ---- FMI 3.0 types (as in the standard's fmi3PlatformTypes.h / fmi3FunctionTypes.h) ---- */
typedef void *fmi3Instance;
typedef void *fmi3InstanceEnvironment;
typedef void *fmi3FMUState;
typedef uint32_t fmi3ValueReference;
typedef float fmi3Float32;
typedef double fmi3Float64;
typedef int8_t fmi3Int8;
typedef uint8_t fmi3UInt8;
typedef int16_t fmi3Int16;
typedef uint16_t fmi3UInt16;
typedef int32_t fmi3Int32;
typedef uint32_t fmi3UInt32;
typedef int64_t fmi3Int64;
typedef uint64_t fmi3UInt64;
typedef bool fmi3Boolean;
typedef const char *fmi3String;
typedef uint8_t fmi3Byte;
typedef const fmi3Byte *fmi3Binary;
typedef bool fmi3Clock;
typedef enum { fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal } fmi3Status;
typedef enum { fmi3Independent, fmi3Constant, fmi3Fixed, fmi3Tunable, fmi3Discrete, fmi3Dependent } fmi3DependencyKind;
typedef enum { fmi3IntervalNotYetKnown, fmi3IntervalUnchanged, fmi3IntervalChanged } fmi3IntervalQualifier;
typedef void (*fmi3LogMessageCallback)(fmi3InstanceEnvironment, fmi3Status, fmi3String, fmi3String);
typedef void (*fmi3IntermediateUpdateCallback)(fmi3InstanceEnvironment, fmi3Float64, fmi3Boolean, fmi3Boolean,
                                               fmi3Boolean, fmi3Boolean, fmi3Boolean *, fmi3Float64 *);
typedef void (*fmi3ClockUpdateCallback)(fmi3InstanceEnvironment);
typedef void (*fmi3LockPreemptionCallback)(void);
typedef void (*fmi3UnlockPreemptionCallback)(void);

/* ---- pythonfmu3's functions used: X(name, (params)) ---- */
#define VR_ARRAY(type) (fmi3Instance, const fmi3ValueReference *, size_t, type, size_t)
#define FMI3_WRAPPED_CALLS(X) \
    X(fmi3EnterInitializationMode, (fmi3Instance, fmi3Boolean, fmi3Float64, fmi3Float64, fmi3Boolean, fmi3Float64)) \
    X(fmi3ExitInitializationMode, (fmi3Instance)) \
    X(fmi3Terminate, (fmi3Instance)) \
    X(fmi3Reset, (fmi3Instance)) \
    X(fmi3GetFloat64, VR_ARRAY(fmi3Float64 *)) \
    X(fmi3GetInt32, VR_ARRAY(fmi3Int32 *)) \
    X(fmi3GetBoolean, VR_ARRAY(fmi3Boolean *)) \
    X(fmi3GetString, VR_ARRAY(fmi3String *)) \
    X(fmi3SetFloat64, VR_ARRAY(const fmi3Float64 *)) \
    X(fmi3SetInt32, VR_ARRAY(const fmi3Int32 *)) \
    X(fmi3SetBoolean, VR_ARRAY(const fmi3Boolean *)) \
    X(fmi3SetString, VR_ARRAY(const fmi3String *)) \
    X(fmi3DoStep, (fmi3Instance, fmi3Float64, fmi3Float64, fmi3Boolean, fmi3Boolean *, fmi3Boolean *, fmi3Boolean *, \
                   fmi3Float64 *)) \
    X(fmi3GetFMUState, (fmi3Instance, fmi3FMUState *)) \
    X(fmi3SetFMUState, (fmi3Instance, fmi3FMUState)) \
    X(fmi3FreeFMUState, (fmi3Instance, fmi3FMUState *)) \
    X(fmi3SerializedFMUStateSize, (fmi3Instance, fmi3FMUState, size_t *)) \
    X(fmi3SerializeFMUState, (fmi3Instance, fmi3FMUState, fmi3Byte *, size_t)) \
    X(fmi3DeserializeFMUState, (fmi3Instance, const fmi3Byte *, size_t, fmi3FMUState *))

typedef fmi3Instance (*instantiate_fn)(fmi3String, fmi3String, fmi3String, fmi3Boolean, fmi3Boolean, fmi3Boolean,
                                       fmi3Boolean, const fmi3ValueReference *, size_t, fmi3InstanceEnvironment,
                                       fmi3LogMessageCallback, fmi3IntermediateUpdateCallback);
#define DECLARE_POINTER(name, params) typedef fmi3Status(*name##_fn) params;
FMI3_WRAPPED_CALLS(DECLARE_POINTER)

static struct {
    void *handle;
    instantiate_fn fmi3InstantiateCoSimulation;
    void (*fmi3FreeInstance)(fmi3Instance);
    void (*finalizePythonInterpreter)(void);
#define POINTER_FIELD(name, params) name##_fn name;
    FMI3_WRAPPED_CALLS(POINTER_FIELD)
} W; /* pythonfmu3's binary */

static void at_exit(void) {
    /* Registered after pythonfmu3's binary was loaded, so it runs before that binary's static destructor. */
    if (W.finalizePythonInterpreter) W.finalizePythonInterpreter();
}

static int load_wrapper(void) {
    if (!(W.handle = open_wrapper(WRAPPER_SUFFIX))) return -1;
    W.fmi3InstantiateCoSimulation = (instantiate_fn)dlsym(W.handle, "fmi3InstantiateCoSimulation");
    W.fmi3FreeInstance = (void (*)(fmi3Instance))dlsym(W.handle, "fmi3FreeInstance");
    W.finalizePythonInterpreter = (void (*)(void))dlsym(W.handle, "finalizePythonInterpreter");
    int missing = !W.fmi3InstantiateCoSimulation || !W.fmi3FreeInstance;
#define RESOLVE(name, params) missing |= !(W.name = (name##_fn)dlsym(W.handle, #name));
    FMI3_WRAPPED_CALLS(RESOLVE)
    if (missing) { set_error("pythonfmu3's binary lacks an fmi3 function", WRAPPER_SUFFIX); return -1; }
    atexit(at_exit);
    return 0;
}

/* ---- instances ---- */

#define MAGIC 0x46524133u /* "FRA3" */
enum { NOT_FATAL, FATAL_IN_PYTHONFMU, FATAL_IN_LOADER }; /* who returned fmi3Fatal, and so what is left */
typedef struct {
    uint32_t magic;
    int fatal;
    int error_logged;                    /* the FMU logged an error during the current call */
    Logging logging;                     /* the host's debug logging and categories */
    fmi3Instance inner;
    fmi3InstanceEnvironment environment; /* the host's */
    fmi3LogMessageCallback log;          /* the host's (NULL: stderr) */
    char *name;
    PyObject *setup;                     /* the slave's setup_experiment (a new reference) */
    States states;                       /* the FMU states it handed out and has not freed */
} Instance;

static void log_to(fmi3LogMessageCallback log, fmi3InstanceEnvironment env, const char *instance, fmi3Status status,
                   const char *message) {
    const char *category = status == fmi3Warning ? "logStatusWarning"
                           : status == fmi3Error ? "logStatusError" : "logStatusFatal";
    if (log)
        log(env, status, category, message);
    else
        fprintf(stderr, "%s: %s\n", instance && *instance ? instance : "fracimp-fmu loader", message);
}

static fmi3Status refuse(Instance *in, const char *format, ...) {
    char message[1024];
    va_list args;
    va_start(args, format);
    vsnprintf(message, sizeof message, format, args);
    va_end(args);
    log_to(in->log, in->environment, in->name, fmi3Error, message);
    return fmi3Error;
}

/* pythonfmu3's logger calls (environment = the loader's record). */
static void own_logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    Instance *in = env;
    if (status >= fmi3Error) in->error_logged = 1;
    if (status >= fmi3Warning || logging_wanted(&in->logging, category))
        log_to(in->log, in->environment, in->name, status, message ? message : "");
}

static Instance *usable(fmi3Instance c, const char *call) {
    Instance *in = c;
    if (!in || in->magic != MAGIC) {
        fprintf(stderr, "fracimp-fmu loader: %s called with an invalid instance\n", call);
        return NULL;
    }
    if (in->fatal) {
        refuse(in, "%s refused: this instance returned fmi3Fatal earlier %s; free it and instantiate a new one",
               call, in->fatal == FATAL_IN_PYTHONFMU ? "and is corrupt (pythonfmu3 0.3.4)"
               : "(a Python exception escaped the slave)");
        return NULL;
    }
    thread_state();
    in->error_logged = 0;
    return in;
}

/* The status of a call as the host sees it: an error logged during the call makes it fmi3Error. */
static fmi3Status settle(Instance *in, fmi3Status status) {
    if (status == fmi3Fatal && !in->fatal) in->fatal = FATAL_IN_PYTHONFMU;
    else if (in->error_logged && status < fmi3Error) status = fmi3Error;
    return status;
}

static fmi3Status null_pointer(Instance *in, const char *call, const char *what) {
    return refuse(in, "%s: %s is NULL; nothing was done", call, what);
}

/* ---- values: the calls pythonfmu3 implements, their arrays checked ---- */

#define VALUE_CALL(name, type, string) \
    EXPORT fmi3Status name(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, type v[], size_t nv) { \
        Instance *in = usable(c, #name); \
        if (!in) return fmi3Error; \
        if (nv != nvr) \
            return refuse(in, #name ": nValues = %zu is not nValueReferences = %zu (every variable of this FMU is " \
                          "a scalar); nothing was done", nv, nvr); \
        if (!nvr) return fmi3OK; \
        if (!vr || !v) return null_pointer(in, #name, "the value reference or value array (nValueReferences > 0)"); \
        if (string) \
            for (size_t i = 0; i < nvr; i++) \
                if (!((const void *const *)v)[i]) return null_pointer(in, #name, "a string of the value array"); \
        return settle(in, W.name(in->inner, vr, nvr, v, nv)); \
    }
VALUE_CALL(fmi3GetFloat64, fmi3Float64, 0)
VALUE_CALL(fmi3GetInt32, fmi3Int32, 0)
VALUE_CALL(fmi3GetBoolean, fmi3Boolean, 0)
VALUE_CALL(fmi3GetString, fmi3String, 0)
VALUE_CALL(fmi3SetFloat64, const fmi3Float64, 0)
VALUE_CALL(fmi3SetInt32, const fmi3Int32, 0)
VALUE_CALL(fmi3SetBoolean, const fmi3Boolean, 0)
VALUE_CALL(fmi3SetString, const fmi3String, 1)

/* The types these FMUs have no variable of: any value reference is refused (pythonfmu3 would abort). */
static fmi3Status no_such_type(fmi3Instance c, const char *call, const fmi3ValueReference vr[], size_t nvr) {
    Instance *in = usable(c, call);
    if (!in) return fmi3Error;
    if (!nvr) return fmi3OK;
    if (!vr) return null_pointer(in, call, "the value reference array (nValueReferences > 0)");
    return refuse(in, "%s: value reference %u is not a variable of this type (this FMU has Float64, Int32 and String "
                  "variables only); nothing was done", call, (unsigned)vr[0]);
}

#define NO_TYPE_CALLS(X) X(Float32) X(Int8) X(UInt8) X(Int16) X(UInt16) X(UInt32) X(Int64) X(UInt64)
#define NO_TYPE(T) \
    EXPORT fmi3Status fmi3Get##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3##T v[], size_t nv) { \
        (void)v; (void)nv; \
        return no_such_type(c, "fmi3Get" #T, vr, nvr); \
    } \
    EXPORT fmi3Status fmi3Set##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3##T v[], \
                                 size_t nv) { \
        (void)v; (void)nv; \
        return no_such_type(c, "fmi3Set" #T, vr, nvr); \
    }
NO_TYPE_CALLS(NO_TYPE)

EXPORT fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t sizes[],
                                fmi3Binary v[], size_t nv) {
    (void)sizes; (void)v; (void)nv;
    return no_such_type(c, "fmi3GetBinary", vr, nvr);
}

EXPORT fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const size_t sizes[],
                                const fmi3Binary v[], size_t nv) {
    (void)sizes; (void)v; (void)nv;
    return no_such_type(c, "fmi3SetBinary", vr, nvr);
}

EXPORT fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Clock v[]) {
    (void)v;
    return no_such_type(c, "fmi3GetClock", vr, nvr);
}

EXPORT fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock v[]) {
    (void)v;
    return no_such_type(c, "fmi3SetClock", vr, nvr);
}

/* ---- what these FMUs do not do: refused (pythonfmu3 would abort or answer wrongly) ---- */

#define UNSUPPORTED_CALLS(X) \
    X(fmi3EnterEventMode, (fmi3Instance c), "Event Mode (hasEventMode = false)") \
    X(fmi3EnterStepMode, (fmi3Instance c), "Event Mode (hasEventMode = false)") \
    X(fmi3UpdateDiscreteStates, (fmi3Instance c, fmi3Boolean *a, fmi3Boolean *b, fmi3Boolean *d, fmi3Boolean *e, \
                                 fmi3Boolean *f, fmi3Float64 *g), "Event Mode (hasEventMode = false)") \
    X(fmi3EvaluateDiscreteStates, (fmi3Instance c), "Event Mode (providesEvaluateDiscreteStates = false)") \
    X(fmi3EnterConfigurationMode, (fmi3Instance c), "structural parameters") \
    X(fmi3ExitConfigurationMode, (fmi3Instance c), "structural parameters") \
    X(fmi3GetIntervalDecimal, (fmi3Instance c, const fmi3ValueReference a[], size_t b, fmi3Float64 d[], \
                               fmi3IntervalQualifier e[]), "clocks") \
    X(fmi3GetIntervalFraction, (fmi3Instance c, const fmi3ValueReference a[], size_t b, fmi3UInt64 d[], \
                                fmi3UInt64 e[], fmi3IntervalQualifier f[]), "clocks") \
    X(fmi3GetShiftDecimal, (fmi3Instance c, const fmi3ValueReference a[], size_t b, fmi3Float64 d[]), "clocks") \
    X(fmi3GetShiftFraction, (fmi3Instance c, const fmi3ValueReference a[], size_t b, fmi3UInt64 d[], fmi3UInt64 e[]), \
      "clocks") \
    X(fmi3SetIntervalDecimal, (fmi3Instance c, const fmi3ValueReference a[], size_t b, const fmi3Float64 d[]), \
      "clocks") \
    X(fmi3SetIntervalFraction, (fmi3Instance c, const fmi3ValueReference a[], size_t b, const fmi3UInt64 d[], \
                                const fmi3UInt64 e[]), "clocks") \
    X(fmi3SetShiftDecimal, (fmi3Instance c, const fmi3ValueReference a[], size_t b, const fmi3Float64 d[]), "clocks") \
    X(fmi3SetShiftFraction, (fmi3Instance c, const fmi3ValueReference a[], size_t b, const fmi3UInt64 d[], \
                             const fmi3UInt64 e[]), "clocks") \
    X(fmi3ActivateModelPartition, (fmi3Instance c, fmi3ValueReference a, fmi3Float64 b), "Scheduled Execution") \
    X(fmi3GetNumberOfVariableDependencies, (fmi3Instance c, fmi3ValueReference a, size_t *b), \
      "variable dependencies at run time (see the modelDescription)") \
    X(fmi3GetVariableDependencies, (fmi3Instance c, fmi3ValueReference a, size_t b[], fmi3ValueReference d[], \
                                    size_t e[], fmi3DependencyKind f[], size_t g), \
      "variable dependencies at run time (see the modelDescription)") \
    X(fmi3GetDirectionalDerivative, (fmi3Instance c, const fmi3ValueReference a[], size_t b, \
                                     const fmi3ValueReference d[], size_t e, const fmi3Float64 f[], size_t g, \
                                     fmi3Float64 h[], size_t i), "derivatives (providesDirectionalDerivatives = false)") \
    X(fmi3GetAdjointDerivative, (fmi3Instance c, const fmi3ValueReference a[], size_t b, const fmi3ValueReference d[], \
                                 size_t e, const fmi3Float64 f[], size_t g, fmi3Float64 h[], size_t i), \
      "derivatives (providesAdjointDerivatives = false)") \
    X(fmi3GetOutputDerivatives, (fmi3Instance c, const fmi3ValueReference a[], size_t b, const fmi3Int32 d[], \
                                 fmi3Float64 e[], size_t f), "output derivatives (maxOutputDerivativeOrder = 0)") \
    X(fmi3EnterContinuousTimeMode, (fmi3Instance c), "Model Exchange") \
    X(fmi3CompletedIntegratorStep, (fmi3Instance c, fmi3Boolean a, fmi3Boolean *b, fmi3Boolean *d), "Model Exchange") \
    X(fmi3SetTime, (fmi3Instance c, fmi3Float64 a), "Model Exchange") \
    X(fmi3SetContinuousStates, (fmi3Instance c, const fmi3Float64 a[], size_t b), "Model Exchange") \
    X(fmi3GetContinuousStateDerivatives, (fmi3Instance c, fmi3Float64 a[], size_t b), "Model Exchange") \
    X(fmi3GetEventIndicators, (fmi3Instance c, fmi3Float64 a[], size_t b), "Model Exchange") \
    X(fmi3GetContinuousStates, (fmi3Instance c, fmi3Float64 a[], size_t b), "Model Exchange") \
    X(fmi3GetNominalsOfContinuousStates, (fmi3Instance c, fmi3Float64 a[], size_t b), "Model Exchange") \
    X(fmi3GetNumberOfEventIndicators, (fmi3Instance c, size_t *a), "Model Exchange") \
    X(fmi3GetNumberOfContinuousStates, (fmi3Instance c, size_t *a), "Model Exchange")
#define UNSUPPORTED(name, params, what) \
    EXPORT fmi3Status name params { \
        Instance *in = usable(c, #name); \
        return in ? refuse(in, #name ": this FMU has no " what " (Co-Simulation without Event Mode; the clocked FMI " \
                           "3.0 build is fracimp build --standalone --fmi-version 3 --clocks); nothing was done") \
                  : fmi3Error; \
    }
UNSUPPORTED_CALLS(UNSUPPORTED)

/* ---- the mode changes and the step ---- */

#define PY_VECTORCALL_ARGUMENTS_OFFSET ((size_t)1 << (8 * sizeof(size_t) - 1))

/* pythonfmu3 drops the start time: the slave gets it first (setup_experiment, which leaves a call out of
 * order to pythonfmu3's fmi3EnterInitializationMode, whose log drain reports the slave's messages). */
EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol, fmi3Float64 t0,
                                              fmi3Boolean stopDef, fmi3Float64 stop) {
    Instance *in = usable(c, "fmi3EnterInitializationMode");
    if (!in) return fmi3Error;
    int gil = P.GILStateEnsure();
    PyObject *args[2] = {NULL, P.FloatFromDouble(t0)};
    PyObject *r = args[1] ? P.Vectorcall(in->setup, args + 1, 1 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL) : NULL;
    P.DecRef(args[1]);
    int raised = r == NULL;
    P.DecRef(r);
    P.ErrClear();
    P.GILStateRelease(gil);
    if (raised) {
        in->fatal = FATAL_IN_LOADER;
        log_to(in->log, in->environment, in->name, fmi3Fatal, "fmi3EnterInitializationMode: the slave's "
               "setup_experiment raised a Python exception (please report)");
        return fmi3Fatal;
    }
    return settle(in, W.fmi3EnterInitializationMode(in->inner, tolDef, tol, t0, stopDef, stop));
}

EXPORT fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    Instance *in = usable(c, "fmi3ExitInitializationMode");
    return in ? settle(in, W.fmi3ExitInitializationMode(in->inner)) : fmi3Error;
}

EXPORT fmi3Status fmi3Terminate(fmi3Instance c) {
    Instance *in = usable(c, "fmi3Terminate");
    return in ? settle(in, W.fmi3Terminate(in->inner)) : fmi3Error;
}

EXPORT fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noPrior,
                             fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                             fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Instance *in = usable(c, "fmi3DoStep");
    if (!in) return fmi3Error;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return null_pointer(in, "fmi3DoStep", "a result pointer (eventHandlingNeeded, terminateSimulation, "
                            "earlyReturn, lastSuccessfulTime)");
    fmi3Boolean event = false, terminate = false, early = false;
    fmi3Float64 last = t;
    fmi3Status status = settle(in, W.fmi3DoStep(in->inner, t, h, noPrior, &event, &terminate, &early, &last));
    *eventHandlingNeeded = false;
    *earlyReturn = false;
    *terminateSimulation = false; /* a refused step ends nothing (the slave keeps its state) */
    *lastSuccessfulTime = status == fmi3OK ? t + h : t;
    return status;
}

/* ---- FMU states: each instance keeps the states it handed out; any other pointer is refused ---- */

static void state_drop(Instance *in, size_t i) {
    fmi3FMUState s = states_remove(&in->states, i);
    W.fmi3FreeFMUState(in->inner, &s);
}

static fmi3Status not_a_state(Instance *in, const char *call, fmi3FMUState s) {
    return refuse(in, "%s: the FMUState %p is %s; nothing was done", call, s,
                  s ? "not one this instance handed out (freed already, or another instance's)" : "NULL");
}

/* A state pythonfmu3 made from bytes the slave refused ({"invalid": message}, CoreSlave3._fmu_state_from_bytes)
 * is logged with its message; 1 if invalid. */
static int state_invalid(Instance *in, fmi3FMUState s) {
    int gil = P.GILStateEnsure(), invalid = 0;
    PyObject *message = P.DictGetItemString((PyObject *)s, "invalid"); /* borrowed; NULL if not a dict */
    if (message) {
        const char *text = text_of(message);
        refuse(in, "%s", text ? text : "fmi3DeserializeFMUState: not a state of this FMU");
        invalid = 1;
    }
    P.ErrClear();
    P.GILStateRelease(gil);
    return invalid;
}

EXPORT fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *s) {
    Instance *in = usable(c, "fmi3GetFMUState");
    if (!in) return fmi3Error;
    if (!s) return null_pointer(in, "fmi3GetFMUState", "the FMUState pointer");
    if (*s && states_find(&in->states, *s) == in->states.n) return not_a_state(in, "fmi3GetFMUState (*FMUState on entry)", *s);
    fmi3FMUState fresh = NULL;
    fmi3Status status = settle(in, W.fmi3GetFMUState(in->inner, &fresh));
    if (fresh && status <= fmi3Warning && !states_add(&in->states, fresh)) status = fmi3Error;
    if (status > fmi3Warning) {
        if (fresh && !in->fatal) W.fmi3FreeFMUState(in->inner, &fresh);
        return status;
    }
    if (*s) state_drop(in, states_find(&in->states, *s)); /* overwritten, as the standard says */
    *s = fresh;
    return status;
}

EXPORT fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState s) {
    Instance *in = usable(c, "fmi3SetFMUState");
    if (!in) return fmi3Error;
    if (states_find(&in->states, s) == in->states.n) return not_a_state(in, "fmi3SetFMUState", s);
    return settle(in, W.fmi3SetFMUState(in->inner, s));
}

EXPORT fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *s) {
    Instance *in = usable(c, "fmi3FreeFMUState");
    if (!in) return fmi3Error;
    if (!s) return null_pointer(in, "fmi3FreeFMUState", "the FMUState pointer");
    if (!*s) return fmi3OK; /* the standard: a NULL state is ignored */
    size_t i = states_find(&in->states, *s);
    if (i == in->states.n) return not_a_state(in, "fmi3FreeFMUState", *s);
    state_drop(in, i);
    *s = NULL;
    return fmi3OK;
}

EXPORT fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState s, size_t *size) {
    Instance *in = usable(c, "fmi3SerializedFMUStateSize");
    if (!in) return fmi3Error;
    if (states_find(&in->states, s) == in->states.n) return not_a_state(in, "fmi3SerializedFMUStateSize", s);
    if (!size) return null_pointer(in, "fmi3SerializedFMUStateSize", "the size pointer");
    return settle(in, W.fmi3SerializedFMUStateSize(in->inner, s, size));
}

EXPORT fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState s, fmi3Byte b[], size_t size) {
    Instance *in = usable(c, "fmi3SerializeFMUState");
    if (!in) return fmi3Error;
    if (states_find(&in->states, s) == in->states.n) return not_a_state(in, "fmi3SerializeFMUState", s);
    if (!b) return null_pointer(in, "fmi3SerializeFMUState", "the byte buffer");
    size_t needed = 0;
    fmi3Status status = settle(in, W.fmi3SerializedFMUStateSize(in->inner, s, &needed));
    if (status > fmi3Warning) return status;
    if (size < needed)
        return refuse(in, "fmi3SerializeFMUState: the buffer holds %zu bytes, the state needs %zu "
                      "(fmi3SerializedFMUStateSize); nothing was written", size, needed);
    return settle(in, W.fmi3SerializeFMUState(in->inner, s, b, needed));
}

EXPORT fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte b[], size_t size, fmi3FMUState *s) {
    Instance *in = usable(c, "fmi3DeserializeFMUState");
    if (!in) return fmi3Error;
    if (!s) return null_pointer(in, "fmi3DeserializeFMUState", "the FMUState pointer");
    if (!b && size) return null_pointer(in, "fmi3DeserializeFMUState", "the byte buffer (size > 0)");
    if (size > INT_MAX) return refuse(in, "fmi3DeserializeFMUState: the size is larger than any state");
    fmi3FMUState fresh = NULL;
    static const fmi3Byte none[1];
    fmi3Status status = settle(in, W.fmi3DeserializeFMUState(in->inner, b ? b : none, size, &fresh));
    if (status <= fmi3Warning && (!fresh || state_invalid(in, fresh))) status = fmi3Error;
    if (status <= fmi3Warning && !states_add(&in->states, fresh)) status = fmi3Error;
    if (status > fmi3Warning) {
        if (fresh && !in->fatal) W.fmi3FreeFMUState(in->inner, &fresh);
        return status;
    }
    *s = fresh;
    return status;
}

/* ---- logging, reset, instances ---- */

/* The host's choice of debug logging is the loader's filter; pythonfmu3 keeps logging everything. */
EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[]) {
    Instance *in = usable(c, "fmi3SetDebugLogging");
    if (!in) return fmi3Error;
    if (n && !cat) return null_pointer(in, "fmi3SetDebugLogging", "the category array (nCategories > 0)");
    if (!logging_set(&in->logging, on, n, cat)) return fmi3Error;
    return fmi3OK;
}

/* fastpath.take() after pythonfmu3 built a slave (GIL held): its setup_experiment, or NULL. */
static PyObject *claim_setup(int built) {
    PyObject *r = P.Vectorcall(g_take, NULL, 0, NULL), *setup = NULL;
    if (built && r && r != P.None && P.TupleSize(r) == 10) {
        PyObject *slave = attribute(P.TupleGetItem(r, 0), "__self__");
        setup = slave ? attribute(slave, "setup_experiment") : NULL;
        P.DecRef(slave);
    }
    P.ErrClear();
    P.DecRef(r);
    return setup;
}

/* pythonfmu3's fmi3Reset builds a new slave: the loader takes its setup_experiment. */
EXPORT fmi3Status fmi3Reset(fmi3Instance c) {
    Instance *in = usable(c, "fmi3Reset");
    if (!in) return fmi3Error;
    int gil = P.GILStateEnsure();
    P.DecRef(in->setup);
    int claimed = claim_begin();
    fmi3Status status = W.fmi3Reset(in->inner);
    in->setup = claimed ? claim_setup(status == fmi3OK) : NULL;
    P.GILStateRelease(gil);
    if (status == fmi3OK && !in->setup) {
        in->fatal = FATAL_IN_LOADER;
        log_to(in->log, in->environment, in->name, fmi3Fatal, "fmi3Reset: the new slave did not offer itself to "
               "the loader (fastpath.py): free this instance");
        return fmi3Fatal;
    }
    return settle(in, status);
}

EXPORT const char *fmi3GetVersion(void) { return "3.0"; }

/* The resource path as pythonfmu3 reads it (an existing absolute folder), or why it is refused. */
static const char *resource_folder(const char *path) {
    struct stat st;
    if (!path || !*path) return "is NULL or empty";
    if (path[0] != '/') return "is not an absolute path";
    if (strstr(path, "%20") || strstr(path, "file://"))
        return "contains \"%20\" or \"file://\", which pythonfmu3 would rewrite";
    if (strlen(path) >= PATH_MAX) return "is too long";
    if (stat(path, &st) != 0 || !S_ISDIR(st.st_mode)) return "does not name an existing folder";
    return NULL;
}

static fmi3Instance refuse_instance(fmi3LogMessageCallback log, fmi3InstanceEnvironment env, const char *name,
                                    const char *call, const char *format, ...) {
    char message[PATH_MAX + 800], detail[PATH_MAX + 600];
    va_list args;
    va_start(args, format);
    vsnprintf(detail, sizeof detail, format, args);
    va_end(args);
    snprintf(message, sizeof message, "%s: %s; no instance was made", call, detail);
    log_to(log, env, name, fmi3Error, message);
    return NULL;
}

EXPORT fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources,
                                                fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                                fmi3Boolean earlyReturnAllowed, const fmi3ValueReference required[],
                                                size_t nRequired, fmi3InstanceEnvironment env,
                                                fmi3LogMessageCallback log, fmi3IntermediateUpdateCallback update) {
    (void)earlyReturnAllowed; (void)required; (void)nRequired; (void)update; /* no intermediate update, no early return */
    const char *call = "fmi3InstantiateCoSimulation";
    if (!name) return refuse_instance(log, env, "", call, "the instance name is NULL");
    if (eventModeUsed)
        return refuse_instance(log, env, name, call, "eventModeUsed = true: this FMU has no Event Mode (hasEventMode = "
                               "false; the clocked FMI 3.0 build is fracimp build --standalone --fmi-version 3 --clocks)");
    const char *why = resource_folder(resources);
    if (why)
        return refuse_instance(log, env, name, call, "the resource path '%.*s' %s", PATH_MAX,
                               resources ? resources : "(NULL)", why);
    char expected[128];
    bundle_guid(resources, " instantiationToken=\"", expected, sizeof expected);
    if (!token || !*expected || strcmp(token, expected) != 0)
        return refuse_instance(log, env, name, call, "the instantiation token '%.200s' is not this FMU's '%s'%s",
                               token ? token : "(NULL)", expected,
                               *expected ? "" : " (neither the resources nor the modelDescription.xml could be read)");
    if (!ready()) {
        log_to(log, env, name, fmi3Fatal, g_error);
        return NULL;
    }
    if (!g_capi)
        return refuse_instance(log, env, name, call, "the Python runtime lacks the C API the loader needs "
                               "(Python 3.9 or later)");
    Instance *in = calloc(1, sizeof *in);
    char *own_name = strdup(name);
    if (!in || !own_name) {
        free(in);
        free(own_name);
        return refuse_instance(log, env, name, call, "out of memory");
    }
    in->log = log;
    in->environment = env;
    in->logging.on = loggingOn;
    in->name = own_name;
    thread_state();
    int gil = P.GILStateEnsure();
    int claimed = claim_begin();
    in->inner = W.fmi3InstantiateCoSimulation(name, token, resources, visible, true, false, false, NULL, 0, in,
                                              own_logger, NULL);
    in->setup = claimed ? claim_setup(in->inner != NULL) : NULL;
    P.GILStateRelease(gil);
    if (in->inner && !in->setup) {
        W.fmi3FreeInstance(in->inner);
        in->inner = NULL;
        log_to(log, env, name, fmi3Error, "fmi3InstantiateCoSimulation: the slave did not offer itself to the loader "
               "(fastpath.py); no instance was made");
    }
    if (!in->inner) {
        if (g_started_python) {
            char message[3 * PATH_MAX];
            runtime_message(message, sizeof message);
            log_to(log, env, name, fmi3Fatal, message);
        }
        free(in->name);
        free(in);
        return NULL;
    }
    in->magic = MAGIC;
    return in;
}

EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources,
                                                 fmi3Boolean visible, fmi3Boolean loggingOn,
                                                 fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    (void)token; (void)resources; (void)visible; (void)loggingOn;
    return refuse_instance(log, env, name ? name : "", "fmi3InstantiateModelExchange",
                           "this FMU supports Co-Simulation only");
}

EXPORT fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resources,
                                                      fmi3Boolean visible, fmi3Boolean loggingOn,
                                                      fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                                      fmi3ClockUpdateCallback clockUpdate,
                                                      fmi3LockPreemptionCallback lock,
                                                      fmi3UnlockPreemptionCallback unlock) {
    (void)token; (void)resources; (void)visible; (void)loggingOn; (void)clockUpdate; (void)lock; (void)unlock;
    return refuse_instance(log, env, name ? name : "", "fmi3InstantiateScheduledExecution",
                           "this FMU supports Co-Simulation only");
}

EXPORT void fmi3FreeInstance(fmi3Instance c) {
    Instance *in = c;
    if (!in || in->magic != MAGIC) return;
    if (in->fatal != FATAL_IN_PYTHONFMU) {
        thread_state();
        int gil = P.GILStateEnsure();
        P.DecRef(in->setup);
        P.GILStateRelease(gil);
        while (in->states.n) state_drop(in, in->states.n - 1);
        W.fmi3FreeInstance(in->inner);
    } else { /* pythonfmu3's record is left alone on purpose: its Python objects were released already */
        log_to(in->log, in->environment, in->name, fmi3Warning, "fmi3FreeInstance after fmi3Fatal: the instance's "
               "memory is left to the process (freeing it would release its Python objects a second time)");
    }
    in->magic = 0;
    free(in->states.items);
    logging_clear(&in->logging);
    free(in->name);
    free(in);
}
