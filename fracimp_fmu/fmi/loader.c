/* The native loader of a fracimp-fmu FMU: binaries/linux64/<modelIdentifier>.so.
 *
 * pythonfmu 0.7.0's binary (shipped beside this one as <modelIdentifier>.pythonfmu.so) does not link
 * libpython and has the faults listed in DESIGN.md section 7. This library is what an FMI host loads;
 * it hands every fmi2 call to pythonfmu's binary and adds what that binary lacks:
 *
 * - Python runtime: a host without a Python interpreter gets the libpython recorded when the FMU was
 *   built (override: FRACIMP_PYTHON_LIBRARY), started without signal handlers, with the recorded
 *   Python home (FRACIMP_PYTHON_HOME, or the host's PYTHONHOME) and the recorded sys.path entries
 *   holding numpy (FRACIMP_PYTHON_PATH). A Python host is left as it is.
 * - Thread states: pythonfmu creates and destroys a Python thread state on every call from a thread
 *   that has none. The loader gives such a thread one state on its first call and keeps it, so
 *   pythonfmu's PyGILState_Ensure/Release only take and drop the GIL; the state is deleted when the
 *   thread ends (pthread key destructor: PyEval_RestoreThread, PyThreadState_Clear,
 *   PyThreadState_DeleteCurrent; PyGILState_Release cannot be used then). The loader pins itself in
 *   memory, since hosts unload FMUs before their threads end.
 * - Fatal guard: after a call on an instance returned fmi2Fatal (pythonfmu has then released the
 *   instance's Python objects but keeps using them), every further call on that instance returns
 *   fmi2Error with a logged message; fmi2FreeInstance of such an instance frees only the loader's
 *   record and leaks pythonfmu's (freeing it would release the Python objects a second time).
 * - Error statuses: pythonfmu returns fmi2OK from every hook but doStep (fmi2Discard at most), so a
 *   bad value or call could only be logged. The loader hands pythonfmu its own logger (always on): a
 *   call during which the FMU logged an error returns fmi2Error. Errors and warnings always reach the
 *   host's logger (as in the Modelica Reference FMUs); other messages only with logging on, in the
 *   categories the host chose (fmi2SetDebugLogging).
 * - Fast path: pythonfmu spends about 1.1-1.5 us on each fmi2DoStep, fmi2SetReal and fmi2GetReal
 *   (PyObject_CallMethod with a format string, then three attribute lookups by name per call for the log
 *   queue), as much as a plant step costs in Python. For a slave that offers itself (CoreSlave, through
 *   fracimp_fmu/fmi/fastpath.py) the loader makes these three calls itself: one vectorcall of the bound
 *   hook, with the same arguments pythonfmu builds, then the log queue drained into the same logger.
 *   The slave is found by a claim on the calling thread around pythonfmu's fmi2Instantiate and fmi2Reset
 *   (fastpath.begin/take, from the loader's own copy of fastpath.py compiled in at build time, so that
 *   the first FMU of a process can claim too); a slave of another class offers nothing and keeps
 *   pythonfmu's path. As the steps bypass pythonfmu, the loader answers fmi2GetRealStatus
 *   (fmi2LastSuccessfulTime) and fmi2GetBooleanStatus (fmi2Terminated) as pythonfmu would. A Python
 *   exception escaping a fast call is logged and returns fmi2Fatal; pythonfmu's record is intact then,
 *   so the instance is refused but freed normally. Everything else stays with pythonfmu.
 *   Fused calls: while the slave steps (its fast_sync says so: step mode, no kept error), the loader
 *   keeps the inputs and outputs itself. fmi2SetReal of inputs and fmi2GetReal of inputs and outputs then
 *   touch no Python (not even the GIL), and fmi2DoStep is one call, fast_step(t, h, inputs) -> outputs:
 *   one Python call per step instead of three, the same values to the bit. Before any other call the
 *   slave gets the inputs set since (so its state, reads and messages are as without the loader), and
 *   after it the loader asks fast_sync again. An fmi2SetReal with a value outside its input's range (NaN
 *   included) goes the plain way, so the slave refuses it with its own message.
 *   FRACIMP_LOADER_FASTPATH=0 (read at the first fmi2Instantiate) turns the fast path off.
 * - Arguments: every argument pythonfmu would crash on or pass on unchecked is checked first, with the
 *   answers of the README ("What a host gets for a bad call"): fmi2Instantiate refuses (NULL, with the
 *   reason logged) a NULL name or callbacks, model exchange, a GUID other than the one in
 *   <resources>/<bundle>/GUID, and a resource location that is not an existing local folder (file:///p,
 *   file://localhost/p and file:/p are accepted, percent escapes decoded, and handed to pythonfmu as
 *   file:///p); Get/Set of every type refuse NULL arrays (and NULL strings); the status inquiries a NULL
 *   result pointer. FMU states: each instance keeps the states it handed out (fmi2GetFMUstate,
 *   fmi2DeSerializeFMUstate) and refuses any other pointer (freed, another instance's, NULL); a serialize
 *   buffer smaller than the state is refused with nothing written; bytes the slave cannot read as a state
 *   of its model are refused at fmi2DeSerializeFMUstate. Each refusal is fmi2Error with a message, and
 *   the instance stays usable. fmi2LastSuccessfulTime and fmi2Terminated are the loader's own record
 *   (a step refused with an error ends nothing; fmi2Reset clears both).
 * - Exit: an atexit hook registered after pythonfmu's binary is loaded runs pythonfmu's
 *   finalizePythonInterpreter before pythonfmu's own static destructor, which avoids its exit-time
 *   use-after-free. An interpreter the loader started is never finalised: no Python runs at exit.
 * - Isolation: pythonfmu's binary is loaded by absolute path with RTLD_LOCAL | RTLD_DEEPBIND, so its
 *   references to its own symbols cannot bind to another pythonfmu FMU a host loaded globally; this
 *   library exports only the fmi2 functions (and pythonfmu's finalizePythonInterpreter, forwarded)
 *   and is linked with -Bsymbolic.
 *
 * Python's C API is reached through dlsym: no Python headers, nothing linked but libdl/libpthread.
 * Messages never contain a '%' (it is doubled), since hosts use log messages as printf formats.
 * The runtime loading, thread states and claims are in loader_python.h, shared with loader3.c (FMI 3.0).
 * The build (fracimp_fmu/fmi/loader.py) writes fracimp_loader_config.h with the recorded values and the
 * source of fastpath.py.
 */
#include "loader_python.h"

#define WRAPPER_SUFFIX ".pythonfmu.so" /* pythonfmu's binary beside this one */

/* ---- FMI 2.0 types (as in the standard's fmi2TypesPlatform.h / fmi2FunctionTypes.h) ---- */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

/* ---- pythonfmu's fmi2 functions: X(name, (params), (args)) ---- */
#define FMI2_INSTANCE_CALLS(X) FMI2_OWN_CALLS(X) FMI2_FORWARDED_CALLS(X)
/* the loader's own versions (which call pythonfmu's, or its fast path) */
#define FMI2_OWN_CALLS(X) \
    X(fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]), (c, on, n, cat)) \
    X(fmi2Reset, (fmi2Component c), (c)) \
    X(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (c, vr, n, v)) \
    X(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (c, vr, n, v)) \
    X(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior), (c, t, h, noPrior)) \
    X(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (c, k, v)) \
    X(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (c, k, v)) \
    X(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (c, vr, n, v)) \
    X(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (c, vr, n, v)) \
    X(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (c, vr, n, v)) \
    X(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]), \
      (c, vr, n, v)) \
    X(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]), \
      (c, vr, n, v)) \
    X(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]), (c, vr, n, v)) \
    X(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s)) \
    X(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s)) \
    X(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s)) \
    X(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *size), (c, s, size)) \
    X(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size), (c, s, b, size)) \
    X(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s), (c, b, size, s)) \
    X(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (c, k, v)) \
    X(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (c, k, v)) \
    X(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (c, k, v))
/* forwarded as they are */
#define FMI2_FORWARDED_CALLS(X) \
    X(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0, fmi2Boolean stopDef, \
                            fmi2Real stop), (c, tolDef, tol, t0, stopDef, stop)) \
    X(fmi2EnterInitializationMode, (fmi2Component c), (c)) \
    X(fmi2ExitInitializationMode, (fmi2Component c), (c)) \
    X(fmi2Terminate, (fmi2Component c), (c)) \
    X(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu, \
                                     const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]), \
      (c, u, nu, z, nz, dv, dz)) \
    X(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, \
                                    const fmi2Integer order[], const fmi2Real v[]), (c, vr, n, order, v)) \
    X(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, \
                                     const fmi2Integer order[], fmi2Real v[]), (c, vr, n, order, v)) \
    X(fmi2CancelStep, (fmi2Component c), (c))

typedef fmi2Component (*instantiate_fn)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                                        fmi2Boolean, fmi2Boolean);
typedef void (*free_instance_fn)(fmi2Component);
#define DECLARE_POINTER(name, params, args) typedef fmi2Status (*name##_fn) params;
FMI2_INSTANCE_CALLS(DECLARE_POINTER)

static struct {
    void *handle;
    instantiate_fn fmi2Instantiate;
    free_instance_fn fmi2FreeInstance;
    void (*finalizePythonInterpreter)(void);
#define POINTER_FIELD(name, params, args) name##_fn name;
    FMI2_INSTANCE_CALLS(POINTER_FIELD)
} W; /* pythonfmu's binary */

/* ---- messages ---- */

/* Copy src into dst (size n) with every '%' doubled: hosts use messages as printf formats. */
static void percent_safe(char *dst, size_t n, const char *src) {
    size_t j = 0;
    for (size_t i = 0; src[i] && j + 2 < n; i++) {
        if (src[i] == '%') dst[j++] = '%';
        dst[j++] = src[i];
    }
    dst[j] = '\0';
}

static void log_to(const fmi2CallbackFunctions *f, const char *instance, fmi2Status status, const char *message) {
    char safe[sizeof g_error * 2];
    percent_safe(safe, sizeof safe, message);
    const char *category = status == fmi2Warning ? "logStatusWarning"
                           : status == fmi2Error ? "logStatusError" : "logStatusFatal";
    if (f && f->logger)
        f->logger(f->componentEnvironment, instance ? instance : "", status, category, safe);
    else
        fprintf(stderr, "%s: %s\n", instance ? instance : "fracimp-fmu loader", message);
}

static void at_exit(void) {
    /* Registered after pythonfmu's binary was loaded, so it runs before that binary's static destructor. */
    if (W.finalizePythonInterpreter) W.finalizePythonInterpreter();
}

static int load_wrapper(void) {
    if (!(W.handle = open_wrapper(WRAPPER_SUFFIX))) return -1;
    W.fmi2Instantiate = (instantiate_fn)dlsym(W.handle, "fmi2Instantiate");
    W.fmi2FreeInstance = (free_instance_fn)dlsym(W.handle, "fmi2FreeInstance");
    W.finalizePythonInterpreter = (void (*)(void))dlsym(W.handle, "finalizePythonInterpreter");
    int missing = !W.fmi2Instantiate || !W.fmi2FreeInstance;
#define RESOLVE(name, params, args) missing |= !(W.name = (name##_fn)dlsym(W.handle, #name));
    FMI2_INSTANCE_CALLS(RESOLVE)
    if (missing) { set_error("pythonfmu's binary lacks an fmi2 function", WRAPPER_SUFFIX); return -1; }
    atexit(at_exit);
    return 0;
}

/* ---- instances ---- */

#define MAGIC 0x46524143u /* "FRAC" */
enum { NOT_FATAL, FATAL_IN_PYTHONFMU, FATAL_ON_FAST_PATH }; /* who returned fmi2Fatal, and so what is left */
typedef struct {
    uint32_t magic;
    int fatal;
    int error_logged;                    /* the FMU logged an error during the current call */
    Logging logging;                     /* the host's debug logging and categories */
    fmi2Component inner;
    const fmi2CallbackFunctions *callbacks; /* the host's */
    fmi2CallbackFunctions own;           /* what pythonfmu gets: our logger, environment = this record */
    char *name;
    struct { PyObject *do_step, *set_real, *get_real, *log_queue; } fast; /* new references, or all NULL */
    struct {                             /* the fused calls (fast_step, fast_sync): inputs and outputs in C */
        PyObject *step, *sync;           /* new references, or NULL */
        size_t n_in, n_out;
        fmi2ValueReference *in_vr, *out_vr;
        double *u, *y;                   /* the inputs as set, the outputs of the last step */
        double *lo, *hi;                 /* the inputs' allowed ranges (a value outside goes the plain way) */
        int ready;                       /* fast_sync said the instance steps: u and y are the slave's */
        int dirty;                       /* u was set here and not yet given to the slave */
    } io;
    int terminated;                      /* the FMU ended itself (fmi2Discard without an error): fmi2Terminated */
    double last_successful_time;         /* fmi2LastSuccessfulTime (pythonfmu's record is stale on the fast path) */
    States states;                       /* the FMU states it handed out and has not freed */
} Instance;

/* pythonfmu's logger calls (messages are plain text used as a format, as pythonfmu passes them). */
static void own_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                       fmi2String message, ...) {
    Instance *in = env;
    if (status >= fmi2Error) in->error_logged = 1;
    const fmi2CallbackFunctions *f = in->callbacks;
    if (!f || !f->logger) return;
    if (status >= fmi2Warning || logging_wanted(&in->logging, category))
        f->logger(f->componentEnvironment, instance, status, category, message);
}

static Instance *usable(fmi2Component c, const char *call) {
    Instance *in = c;
    if (!in || in->magic != MAGIC) {
        fprintf(stderr, "fracimp-fmu loader: %s called with an invalid instance\n", call);
        return NULL;
    }
    if (in->fatal) {
        char message[256];
        snprintf(message, sizeof message, "%s refused: this instance returned fmi2Fatal earlier %s; free it and "
                 "instantiate a new one", call, in->fatal == FATAL_IN_PYTHONFMU ? "and is corrupt (pythonfmu 0.7.0)"
                 : "(a Python exception escaped the slave)");
        log_to(in->callbacks, in->name, fmi2Error, message);
        return NULL;
    }
    thread_state();
    return in;
}

/* The status of a call as the host sees it: an error logged during the call makes it fmi2Error. */
static fmi2Status settle(Instance *in, fmi2Status status) {
    if (status == fmi2Fatal && !in->fatal) in->fatal = FATAL_IN_PYTHONFMU;
    else if (in->error_logged && status < fmi2Error) status = fmi2Error;
    return status;
}

static fmi2Status io_before(Instance *in);
static void io_after(Instance *in);

#define FORWARD(name, params, args) \
    EXPORT fmi2Status name params { \
        Instance *in = usable(c, #name); \
        if (!in) return fmi2Error; \
        c = in->inner; \
        in->error_logged = 0; \
        if (io_before(in) == fmi2Fatal) return fmi2Fatal; \
        fmi2Status status = W.name args; \
        io_after(in); \
        return settle(in, status); \
    }
FMI2_FORWARDED_CALLS(FORWARD)

/* ---- fast path: fmi2DoStep, fmi2SetReal and fmi2GetReal call the slave's hooks directly ---- */

static void release_fast(Instance *in) { /* GIL held */
    P.DecRef(in->fast.do_step);
    P.DecRef(in->fast.set_real);
    P.DecRef(in->fast.get_real);
    P.DecRef(in->fast.log_queue);
    memset(&in->fast, 0, sizeof in->fast);
    P.DecRef(in->io.step);
    P.DecRef(in->io.sync);
    free(in->io.in_vr); /* out_vr is in the same block, y, lo and hi in u's */
    free(in->io.u);
    memset(&in->io, 0, sizeof in->io);
}

/* The fused calls, their value references (tuples of ints), the inputs' ranges (tuples of floats) and
 * buffers; 0 if they do not fit (GIL held). */
static int io_setup(Instance *in, PyObject *step, PyObject *sync, PyObject *in_vrs, PyObject *out_vrs, PyObject *lo,
                    PyObject *hi) {
    ptrdiff_t n_in = P.TupleSize(in_vrs), n_out = P.TupleSize(out_vrs);
    if (step == P.None || sync == P.None || n_in < 0 || n_out < 0 || P.TupleSize(lo) != n_in ||
        P.TupleSize(hi) != n_in) return 0;
    size_t n = (size_t)(n_in + n_out);
    fmi2ValueReference *vr = calloc(n + 1, sizeof *vr); /* in_vr then out_vr */
    double *values = calloc(n + 2 * n_in + 1, sizeof *values); /* u, y, lo, hi */
    int good = vr && values;
    for (size_t i = 0; good && i < n; i++) {
        long v = P.LongAsLong(P.TupleGetItem(i < (size_t)n_in ? in_vrs : out_vrs, i < (size_t)n_in ? i : i - n_in));
        good = v >= 0;
        vr[i] = (fmi2ValueReference)v;
    }
    for (ptrdiff_t i = 0; good && i < n_in; i++) {
        values[n + i] = P.FloatAsDouble(P.TupleGetItem(lo, i));
        values[n + n_in + i] = P.FloatAsDouble(P.TupleGetItem(hi, i));
        good = !P.ErrOccurred() && values[n + i] <= values[n + n_in + i];
    }
    if (!good) {
        free(vr);
        free(values);
        return 0;
    }
    in->io.in_vr = vr;
    in->io.out_vr = vr + n_in;
    in->io.u = values;
    in->io.y = values + n_in;
    in->io.lo = values + n;
    in->io.hi = values + n + n_in;
    in->io.n_in = (size_t)n_in;
    in->io.n_out = (size_t)n_out;
    in->io.step = step;
    in->io.sync = sync;
    P.IncRef(step);
    P.IncRef(sync);
    return 1;
}

/* fastpath.take() after it (GIL held): the slave that offered itself becomes the instance's fast path,
 * if pythonfmu built it (built) and its log queue is a list as pythonfmu needs. */
static void claim_take(Instance *in, int built) {
    PyObject *r = P.Vectorcall(g_take, NULL, 0, NULL);
    if (built && r && r != P.None && P.TupleSize(r) == 10 && P.ListSize(P.TupleGetItem(r, 3)) >= 0) {
        PyObject **slot[] = {&in->fast.do_step, &in->fast.set_real, &in->fast.get_real, &in->fast.log_queue};
        for (int i = 0; i < 4; i++) {
            *slot[i] = P.TupleGetItem(r, i);
            P.IncRef(*slot[i]);
        }
        io_setup(in, P.TupleGetItem(r, 4), P.TupleGetItem(r, 5), P.TupleGetItem(r, 6), P.TupleGetItem(r, 7),
                 P.TupleGetItem(r, 8), P.TupleGetItem(r, 9));
    }
    P.ErrClear();
    P.DecRef(r);
}

/* pythonfmu's clearLogBuffer: each queued message to its logger (ours), then the queue emptied (GIL held). */
static void drain(Instance *in) {
    ptrdiff_t n = P.ListSize(in->fast.log_queue);
    for (ptrdiff_t i = 0; i < n; i++) {
        PyObject *item = P.ListGetItem(in->fast.log_queue, i);
        if (!item) break; /* the queue shrank: an attribute ran Python code */
        PyObject *msg = attribute(item, "msg"), *category = attribute(item, "category");
        PyObject *status = attribute(item, "status");
        long s = status ? P.LongAsLong(status) : fmi2Error;
        if (s == -1) { P.ErrClear(); s = fmi2Error; }
        const char *text = text_of(msg), *cat = text_of(category);
        own_logger(in, in->name, (fmi2Status)s, cat && *cat ? cat : NULL, text ? text : ""); /* as pythonfmu */
        P.DecRef(msg);
        P.DecRef(category);
        P.DecRef(status);
    }
    if (n > 0) P.ListSetSlice(in->fast.log_queue, 0, n, NULL);
    P.ErrClear();
}

/* A Python exception escaped a hook (the slave's hooks never let one out): logged as fmi2Fatal, and the
 * instance refused from now on. pythonfmu's record is intact, so fmi2FreeInstance frees it (GIL held). */
static fmi2Status escaped(Instance *in, const char *call, const char *hook) {
    PyObject *type = NULL, *value = NULL, *traceback = NULL;
    P.ErrFetch(&type, &value, &traceback);
    P.ErrNormalizeException(&type, &value, &traceback);
    PyObject *name = type ? attribute(type, "__name__") : NULL, *str = value ? P.ObjectStr(value) : NULL;
    const char *n = text_of(name), *s = text_of(str);
    char message[4096];
    snprintf(message, sizeof message, "%s: the slave's %s raised %s: %s", call, hook, n ? n : "an exception",
             s ? s : "");
    P.DecRef(name);
    P.DecRef(str);
    P.DecRef(type);
    P.DecRef(value);
    P.DecRef(traceback);
    drain(in); /* what the hook logged first, as pythonfmu does */
    log_to(in->callbacks, in->name, fmi2Fatal, message);
    in->fatal = FATAL_ON_FAST_PATH;
    return fmi2Fatal;
}

static PyObject *vr_list(const fmi2ValueReference vr[], size_t n) { /* as pythonfmu: Py_BuildValue("i", vr) */
    PyObject *list = P.ListNew((ptrdiff_t)n);
    for (size_t i = 0; list && i < n; i++) {
        PyObject *item = P.LongFromLong((int)vr[i]);
        if (!item || P.ListSetItem(list, (ptrdiff_t)i, item) != 0) { P.DecRef(list); list = NULL; }
    }
    return list;
}

static PyObject *real_list(const fmi2Real v[], size_t n) {
    PyObject *list = P.ListNew((ptrdiff_t)n);
    for (size_t i = 0; list && i < n; i++) {
        PyObject *item = P.FloatFromDouble(v[i]);
        if (!item || P.ListSetItem(list, (ptrdiff_t)i, item) != 0) { P.DecRef(list); list = NULL; }
    }
    return list;
}

static fmi2Status fast_do_step(Instance *in, fmi2Real t, fmi2Real h) {
    int gil = P.GILStateEnsure();
    PyObject *args[3] = {NULL, P.FloatFromDouble(t), P.FloatFromDouble(h)}; /* args[0]: room for self */
    PyObject *r = args[1] && args[2]
                  ? P.Vectorcall(in->fast.do_step, args + 1, 2 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL) : NULL;
    P.DecRef(args[1]);
    P.DecRef(args[2]);
    int ok = r ? P.ObjectIsTrue(r) : -1;
    P.DecRef(r);
    fmi2Status status = fmi2Fatal;
    if (ok < 0) escaped(in, "fmi2DoStep", "do_step");
    else {
        drain(in);
        status = ok ? fmi2OK : fmi2Discard;
    }
    P.GILStateRelease(gil);
    return status;
}

static fmi2Status fast_set_real(Instance *in, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    int gil = P.GILStateEnsure();
    PyObject *args[3] = {NULL, vr_list(vr, n), real_list(v, n)};
    PyObject *r = args[1] && args[2]
                  ? P.Vectorcall(in->fast.set_real, args + 1, 2 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL) : NULL;
    P.DecRef(args[1]);
    P.DecRef(args[2]);
    fmi2Status status = fmi2OK;
    if (!r) status = escaped(in, "fmi2SetReal", "set_real");
    else drain(in);
    P.DecRef(r);
    P.GILStateRelease(gil);
    return status;
}

static fmi2Status fast_get_real(Instance *in, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    int gil = P.GILStateEnsure();
    PyObject *args[2] = {NULL, vr_list(vr, n)};
    PyObject *r = args[1] ? P.Vectorcall(in->fast.get_real, args + 1, 1 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL)
                          : NULL;
    P.DecRef(args[1]);
    fmi2Status status = fmi2OK;
    if (!r) status = escaped(in, "fmi2GetReal", "get_real");
    else {
        int good = P.ListSize(r) == (ptrdiff_t)n;
        for (size_t i = 0; good && i < n; i++) {
            v[i] = P.FloatAsDouble(P.ListGetItem(r, (ptrdiff_t)i));
            good = !(v[i] == -1.0 && P.ErrOccurred());
        }
        P.ErrClear();
        drain(in);
        if (!good) {
            char message[200];
            snprintf(message, sizeof message, "fmi2GetReal: the slave's get_real did not return a list of %zu "
                     "floats", n);
            log_to(in->callbacks, in->name, fmi2Error, message);
            status = fmi2Error;
        }
    }
    P.DecRef(r);
    P.GILStateRelease(gil);
    return status;
}

/* ---- fused calls: while the slave steps, inputs and outputs live here; one Python call per step ---- */

/* fast_sync(): while the slave steps (step mode, no kept error), its inputs and outputs become the
 * loader's and the fused calls are used; else pythonfmu's hooks are (GIL held). */
static void io_sync(Instance *in) {
    in->io.ready = 0;
    PyObject *r = P.Vectorcall(in->io.sync, NULL, 0, NULL);
    if (r && r != P.None && P.TupleSize(r) == 2) {
        PyObject *u = P.TupleGetItem(r, 0), *y = P.TupleGetItem(r, 1);
        int good = P.ListSize(u) == (ptrdiff_t)in->io.n_in && P.ListSize(y) == (ptrdiff_t)in->io.n_out;
        for (size_t i = 0; good && i < in->io.n_in + in->io.n_out; i++) {
            double v = P.FloatAsDouble(i < in->io.n_in ? P.ListGetItem(u, i) : P.ListGetItem(y, i - in->io.n_in));
            good = !(v == -1.0 && P.ErrOccurred());
            in->io.u[i] = v; /* y follows u */
        }
        in->io.ready = good;
    }
    P.ErrClear();
    P.DecRef(r);
}

/* Around a call the fused path does not make: the slave gets the inputs set here first, and is asked
 * afterwards whether it still steps. io_before returns fmi2Fatal if the slave raised. */
static fmi2Status io_before(Instance *in) {
    if (!in->io.dirty) return fmi2OK;
    in->io.dirty = 0;
    return fast_set_real(in, in->io.in_vr, in->io.n_in, in->io.u);
}

static void io_after(Instance *in) {
    if (!in->io.step || in->fatal) return;
    int gil = P.GILStateEnsure();
    io_sync(in);
    P.GILStateRelease(gil);
}

/* fmi2SetReal of inputs only, into the loader's copy; 0 (nothing written) if a reference is not an input or
 * a value is outside its input's range (NaN included): the slave then refuses the call with its message. */
static int io_set(Instance *in, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    size_t at[8];
    if (n > sizeof at / sizeof *at || (n && (!vr || !v))) return 0;
    for (size_t i = 0; i < n; i++) {
        for (at[i] = 0; at[i] < in->io.n_in && in->io.in_vr[at[i]] != vr[i]; at[i]++) {}
        if (at[i] == in->io.n_in || !(v[i] >= in->io.lo[at[i]] && v[i] <= in->io.hi[at[i]])) return 0;
    }
    for (size_t i = 0; i < n; i++) in->io.u[at[i]] = v[i];
    in->io.dirty |= n > 0;
    return 1;
}

/* fmi2GetReal of inputs and outputs only, from the loader's copy; 0 if a reference is neither (the values
 * written so far are then overwritten by the plain call). */
static int io_get(Instance *in, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    size_t all = in->io.n_in + in->io.n_out;
    if (n && (!vr || !v)) return 0;
    for (size_t i = 0; i < n; i++) {
        size_t j = 0;
        while (j < all && in->io.in_vr[j] != vr[i]) j++; /* out_vr follows in_vr, y follows u */
        if (j == all) return 0;
        v[i] = in->io.u[j];
    }
    return 1;
}

/* fast_step(t, h, inputs): the step, with the inputs set here; its outputs become the loader's. A refused
 * or failed step (None, logged by the slave) is fmi2Discard; the slave took the inputs either way. */
static fmi2Status io_step(Instance *in, fmi2Real t, fmi2Real h) {
    int gil = P.GILStateEnsure();
    PyObject *args[4] = {NULL, P.FloatFromDouble(t), P.FloatFromDouble(h), real_list(in->io.u, in->io.n_in)};
    PyObject *r = args[1] && args[2] && args[3]
                  ? P.Vectorcall(in->io.step, args + 1, 3 | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL) : NULL;
    for (int i = 1; i < 4; i++) P.DecRef(args[i]);
    in->io.dirty = 0;
    fmi2Status status = fmi2OK;
    if (!r) {
        status = escaped(in, "fmi2DoStep", "fast_step");
        P.GILStateRelease(gil);
        return status;
    }
    if (r == P.None) {
        status = fmi2Discard;
        io_sync(in);
    } else {
        int good = P.ListSize(r) == (ptrdiff_t)in->io.n_out;
        for (size_t i = 0; good && i < in->io.n_out; i++) {
            in->io.y[i] = P.FloatAsDouble(P.ListGetItem(r, i));
            good = !(in->io.y[i] == -1.0 && P.ErrOccurred());
        }
        P.ErrClear();
        if (!good) {
            char message[200];
            snprintf(message, sizeof message, "fmi2DoStep: the slave's fast_step did not return a list of %zu "
                     "floats", in->io.n_out);
            log_to(in->callbacks, in->name, fmi2Error, message);
            status = fmi2Error;
            io_sync(in);
        }
    }
    P.DecRef(r);
    drain(in);
    P.GILStateRelease(gil);
    return status;
}

static fmi2Status null_pointer(Instance *in, const char *call, const char *what) {
    char message[200];
    snprintf(message, sizeof message, "%s: %s is NULL", call, what);
    log_to(in->callbacks, in->name, fmi2Error, message);
    return fmi2Error;
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior) {
    Instance *in = usable(c, "fmi2DoStep");
    if (!in) return fmi2Error;
    in->error_logged = 0;
    fmi2Status status;
    if (in->io.ready) { /* its inputs were set in range (io_set) */
        status = io_step(in, t, h);
    } else if (in->fast.do_step) {
        if (io_before(in) == fmi2Fatal) return fmi2Fatal;
        status = fast_do_step(in, t, h);
        io_after(in);
    } else {
        status = W.fmi2DoStep(in->inner, t, h, noPrior);
    }
    if (status == fmi2OK && !in->error_logged) { /* pythonfmu's record, but a refused step ends nothing */
        in->last_successful_time = t + h;
    } else if (status == fmi2Discard && !in->error_logged) {
        in->last_successful_time = t;
        in->terminated = 1;
    }
    return settle(in, status);
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Instance *in = usable(c, "fmi2SetReal");
    if (!in) return fmi2Error;
    in->error_logged = 0;
    if (in->io.ready && io_set(in, vr, n, v)) return fmi2OK;
    if (!in->fast.set_real) return settle(in, W.fmi2SetReal(in->inner, vr, n, v));
    if (!n) return fmi2OK;
    if (!vr || !v) return null_pointer(in, "fmi2SetReal", "the value reference or value array (nvr > 0)");
    if (io_before(in) == fmi2Fatal) return fmi2Fatal;
    fmi2Status status = fast_set_real(in, vr, n, v);
    io_after(in);
    return settle(in, status);
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Instance *in = usable(c, "fmi2GetReal");
    if (!in) return fmi2Error;
    in->error_logged = 0;
    if (in->io.ready && io_get(in, vr, n, v)) return fmi2OK;
    if (!in->fast.get_real) return settle(in, W.fmi2GetReal(in->inner, vr, n, v));
    if (!n) return fmi2OK;
    if (!vr || !v) return null_pointer(in, "fmi2GetReal", "the value reference or value array (nvr > 0)");
    if (io_before(in) == fmi2Fatal) return fmi2Fatal;
    return settle(in, fast_get_real(in, vr, n, v));
}

/* The two status kinds pythonfmu answers from its record of the steps: the loader's (the fast path bypasses
 * pythonfmu, and a refused step is not an end). The other kinds go to pythonfmu. */
#define STATUS_CALL(name, type, own_kind, own_value) \
    EXPORT fmi2Status name(fmi2Component c, const fmi2StatusKind k, type *v) { \
        Instance *in = usable(c, #name); \
        if (!in) return fmi2Error; \
        in->error_logged = 0; \
        if (!v) return null_pointer(in, #name, "the value pointer"); \
        if ((int)k != own_kind) return settle(in, W.name(in->inner, k, v)); \
        *v = own_value; \
        return fmi2OK; \
    }
STATUS_CALL(fmi2GetRealStatus, fmi2Real, fmi2LastSuccessfulTime, in->last_successful_time)
STATUS_CALL(fmi2GetBooleanStatus, fmi2Boolean, fmi2Terminated, in->terminated)
STATUS_CALL(fmi2GetStatus, fmi2Status, -1, fmi2OK)
STATUS_CALL(fmi2GetIntegerStatus, fmi2Integer, -1, 0)
STATUS_CALL(fmi2GetStringStatus, fmi2String, -1, NULL)

/* Get/Set Integer, Boolean, String: the arrays checked (all or nothing: a NULL string refuses the call). */
#define ARRAY_CALL(name, type, string) \
    EXPORT fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, type v[]) { \
        Instance *in = usable(c, #name); \
        if (!in) return fmi2Error; \
        in->error_logged = 0; \
        if (!n) return fmi2OK; \
        if (!vr || !v) return null_pointer(in, #name, "the value reference or value array (nvr > 0)"); \
        if (string) \
            for (size_t i = 0; i < n; i++) \
                if (!((const void *const *)v)[i]) return null_pointer(in, #name, "a string of the value array"); \
        if (io_before(in) == fmi2Fatal) return fmi2Fatal; \
        fmi2Status status = W.name(in->inner, vr, n, v); \
        io_after(in); \
        return settle(in, status); \
    }
ARRAY_CALL(fmi2GetInteger, fmi2Integer, 0)
ARRAY_CALL(fmi2GetBoolean, fmi2Boolean, 0)
ARRAY_CALL(fmi2GetString, fmi2String, 0)
ARRAY_CALL(fmi2SetInteger, const fmi2Integer, 0)
ARRAY_CALL(fmi2SetBoolean, const fmi2Boolean, 0)
ARRAY_CALL(fmi2SetString, const fmi2String, 1)

/* ---- FMU states: each instance keeps the states it handed out; any other pointer is refused ---- */

static void state_drop(Instance *in, size_t i) {
    fmi2FMUstate s = states_remove(&in->states, i);
    W.fmi2FreeFMUstate(in->inner, &s);
}

static fmi2Status not_a_state(Instance *in, const char *call, fmi2FMUstate s) {
    char message[300];
    snprintf(message, sizeof message, "%s: the FMUstate %p is %s; nothing was done", call, s,
             s ? "not one this instance handed out (freed already, or another instance's)" : "NULL");
    log_to(in->callbacks, in->name, fmi2Error, message);
    return fmi2Error;
}

/* A state pythonfmu made from bytes the slave refused ({"invalid": message}, see CoreSlave._fmu_state_from_bytes):
 * its message, or NULL for a good state. */
static int state_invalid(Instance *in, fmi2FMUstate s, const char *call) {
    if (!P.DictGetItemString || !P.GILStateRelease) return 0;
    int gil = P.GILStateEnsure(), invalid = 0;
    PyObject *message = P.DictGetItemString((PyObject *)s, "invalid"); /* borrowed; NULL if not a dict */
    if (message) {
        const char *text = text_of(message);
        char line[4096];
        snprintf(line, sizeof line, "%s", text ? text : call);
        log_to(in->callbacks, in->name, fmi2Error, line);
        invalid = 1;
    }
    P.ErrClear();
    P.GILStateRelease(gil);
    return invalid;
}

#define STATE_CALL_BEGIN(name) \
    Instance *in = usable(c, #name); \
    if (!in) return fmi2Error; \
    in->error_logged = 0; \
    if (io_before(in) == fmi2Fatal) return fmi2Fatal;

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    STATE_CALL_BEGIN(fmi2GetFMUstate)
    if (!s) return null_pointer(in, "fmi2GetFMUstate", "the FMUstate pointer");
    if (*s && states_find(&in->states, *s) == in->states.n) return not_a_state(in, "fmi2GetFMUstate (*FMUstate on entry)", *s);
    fmi2FMUstate fresh = NULL;
    fmi2Status status = settle(in, W.fmi2GetFMUstate(in->inner, &fresh));
    if (fresh && status <= fmi2Warning && !states_add(&in->states, fresh)) status = fmi2Error;
    if (status > fmi2Warning) {
        if (fresh && !in->fatal) W.fmi2FreeFMUstate(in->inner, &fresh);
        return status;
    }
    if (*s) state_drop(in, states_find(&in->states, *s)); /* overwritten, as the standard says */
    *s = fresh;
    return status;
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    STATE_CALL_BEGIN(fmi2SetFMUstate)
    if (states_find(&in->states, s) == in->states.n) return not_a_state(in, "fmi2SetFMUstate", s);
    fmi2Status status = W.fmi2SetFMUstate(in->inner, s);
    io_after(in);
    return settle(in, status);
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    STATE_CALL_BEGIN(fmi2FreeFMUstate)
    if (!s) return null_pointer(in, "fmi2FreeFMUstate", "the FMUstate pointer");
    if (!*s) return fmi2OK; /* the standard: a NULL state is ignored */
    size_t i = states_find(&in->states, *s);
    if (i == in->states.n) return not_a_state(in, "fmi2FreeFMUstate", *s);
    state_drop(in, i);
    *s = NULL;
    return fmi2OK;
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    STATE_CALL_BEGIN(fmi2SerializedFMUstateSize)
    if (states_find(&in->states, s) == in->states.n) return not_a_state(in, "fmi2SerializedFMUstateSize", s);
    if (!size) return null_pointer(in, "fmi2SerializedFMUstateSize", "the size pointer");
    return settle(in, W.fmi2SerializedFMUstateSize(in->inner, s, size));
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size) {
    STATE_CALL_BEGIN(fmi2SerializeFMUstate)
    if (states_find(&in->states, s) == in->states.n) return not_a_state(in, "fmi2SerializeFMUstate", s);
    if (!b) return null_pointer(in, "fmi2SerializeFMUstate", "the byte buffer");
    size_t needed = 0;
    fmi2Status status = settle(in, W.fmi2SerializedFMUstateSize(in->inner, s, &needed));
    if (status > fmi2Warning) return status;
    if (size < needed) {
        char message[300];
        snprintf(message, sizeof message, "fmi2SerializeFMUstate: the buffer holds %zu bytes, the state needs %zu "
                 "(fmi2SerializedFMUstateSize); nothing was written", size, needed);
        log_to(in->callbacks, in->name, fmi2Error, message);
        return fmi2Error;
    }
    return settle(in, W.fmi2SerializeFMUstate(in->inner, s, b, needed));
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s) {
    STATE_CALL_BEGIN(fmi2DeSerializeFMUstate)
    if (!s) return null_pointer(in, "fmi2DeSerializeFMUstate", "the FMUstate pointer");
    if (!b && size) return null_pointer(in, "fmi2DeSerializeFMUstate", "the byte buffer (size > 0)");
    if (size > INT_MAX) {
        log_to(in->callbacks, in->name, fmi2Error, "fmi2DeSerializeFMUstate: the size is larger than any state");
        return fmi2Error;
    }
    fmi2FMUstate fresh = NULL;
    static const fmi2Byte none[1];
    fmi2Status status = settle(in, W.fmi2DeSerializeFMUstate(in->inner, b ? b : none, size, &fresh));
    if (status <= fmi2Warning && (!fresh || state_invalid(in, fresh, "fmi2DeSerializeFMUstate")))
        status = fmi2Error;
    if (status <= fmi2Warning && !states_add(&in->states, fresh)) status = fmi2Error;
    if (status > fmi2Warning) {
        if (fresh && !in->fatal) W.fmi2FreeFMUstate(in->inner, &fresh);
        return status;
    }
    *s = fresh;
    return status;
}

/* The host's choice of debug logging is the loader's filter; pythonfmu keeps logging everything. */
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    Instance *in = usable(c, "fmi2SetDebugLogging");
    if (!in) return fmi2Error;
    if (!logging_set(&in->logging, on, n, cat)) return fmi2Error;
    return fmi2OK;
}

/* pythonfmu's fmi2Reset builds a new slave: the fast path follows it. */
EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    Instance *in = usable(c, "fmi2Reset");
    if (!in) return fmi2Error;
    in->error_logged = 0;
    int fast = g_fast, gil = fast ? P.GILStateEnsure() : 0;
    if (fast) release_fast(in); /* pythonfmu drops the old slave: so does the loader */
    int claimed = fast && claim_begin();
    fmi2Status status = W.fmi2Reset(in->inner);
    if (claimed) claim_take(in, status == fmi2OK);
    in->terminated = 0;
    in->last_successful_time = NAN;
    if (fast) P.GILStateRelease(gil);
    return settle(in, status);
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }

EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

static int hex_digit(char c) {
    return c >= '0' && c <= '9' ? c - '0' : c >= 'a' && c <= 'f' ? c - 'a' + 10 : c >= 'A' && c <= 'F' ? c - 'A' + 10 : -1;
}

/* The resource location as pythonfmu can read it ("file://" and an absolute path, percent escapes decoded)
 * into out, or a reason (a static string) why it is refused. RFC 8089: file:///p, file://localhost/p,
 * file:/p. */
static const char *resource_folder(const char *uri, char *out, size_t n) {
    if (!uri || !*uri) return "is NULL or empty";
    if (strncasecmp(uri, "file:", 5) != 0) return "is not a file: URI (only local folders are supported)";
    const char *path = uri + 5;
    if (path[0] == '/' && path[1] == '/') {
        const char *host = path + 2, *slash = strchr(host, '/');
        if (!slash) return "has no path";
        size_t len = (size_t)(slash - host);
        if (len && !(len == 9 && strncasecmp(host, "localhost", 9) == 0)) return "names a host other than localhost";
        path = slash;
    }
    if (path[0] != '/') return "is not an absolute file: URI";
    size_t j = snprintf(out, n, "file://");
    for (size_t i = 0; path[i]; i++) {
        char c = path[i];
        if (c == '%') {
            int hi = hex_digit(path[i + 1]), lo = hi < 0 ? -1 : hex_digit(path[i + 2]);
            if (lo < 0 || (hi == 0 && lo == 0)) return "has a malformed percent escape";
            c = (char)(16 * hi + lo);
            i += 2;
        }
        if (j + 2 > n) return "is too long";
        out[j++] = c;
    }
    out[j] = '\0';
    struct stat st;
    if (stat(out + 7, &st) != 0 || !S_ISDIR(st.st_mode)) return "does not name an existing folder";
    return NULL;
}

static fmi2Component refuse_instance(const fmi2CallbackFunctions *callbacks, fmi2String name, const char *what,
                                     const char *detail) {
    char message[PATH_MAX + 600];
    snprintf(message, sizeof message, "fmi2Instantiate: %s%s; no instance was made", what, detail ? detail : "");
    log_to(callbacks, name, fmi2Error, message);
    return NULL;
}

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                     const fmi2CallbackFunctions *callbacks, fmi2Boolean visible,
                                     fmi2Boolean loggingOn) {
    if (!callbacks) return refuse_instance(NULL, name, "the callback functions are NULL", NULL);
    if (!name) return refuse_instance(callbacks, "", "the instance name is NULL", NULL);
    if (type != fmi2CoSimulation)
        return refuse_instance(callbacks, name, "this FMU supports co-simulation only (fmuType = fmi2CoSimulation), "
                               "not model exchange", NULL);
    char folder[PATH_MAX + 16];
    const char *why = resource_folder(resources, folder, sizeof folder);
    if (why) {
        char detail[PATH_MAX + 100];
        snprintf(detail, sizeof detail, " '%.*s' %s", PATH_MAX, resources ? resources : "(NULL)", why);
        return refuse_instance(callbacks, name, "the resource location", detail);
    }
    resources = folder;
    char expected[128];
    bundle_guid(folder + 7, " guid=\"", expected, sizeof expected);
    if (!guid || !*expected || strcmp(guid, expected) != 0) {
        char detail[600];
        snprintf(detail, sizeof detail, " '%.200s' is not this FMU's '%s'%s", guid ? guid : "(NULL)", expected,
                 *expected ? "" : " (neither the resources nor the modelDescription.xml could be read)");
        return refuse_instance(callbacks, name, "the GUID", detail);
    }
    if (!ready()) {
        log_to(callbacks, name, fmi2Fatal, g_error);
        return NULL;
    }
    Instance *in = calloc(1, sizeof *in);
    if (!in) return NULL;
    in->callbacks = callbacks;
    in->logging.on = loggingOn != 0;
    in->last_successful_time = NAN; /* pythonfmu's record before any step */
    if (callbacks) in->own = *callbacks;
    in->own.logger = own_logger;
    in->own.componentEnvironment = in;
    thread_state();
    int fast = g_fast, gil = fast ? P.GILStateEnsure() : 0;
    int claimed = fast && claim_begin();
    in->inner = W.fmi2Instantiate(name, type, guid, resources, &in->own, visible, 1);
    if (claimed) claim_take(in, in->inner != NULL);
    if (fast) P.GILStateRelease(gil);
    if (!in->inner) {
        if (g_started_python) {
            char message[3 * PATH_MAX];
            runtime_message(message, sizeof message);
            log_to(callbacks, name, fmi2Fatal, message);
        }
        free(in);
        return NULL;
    }
    in->magic = MAGIC;
    in->name = strdup(name ? name : "");
    return in;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Instance *in = c;
    if (!in || in->magic != MAGIC) return;
    if (in->fatal != FATAL_IN_PYTHONFMU) {
        thread_state();
        if (in->fast.do_step) {
            int gil = P.GILStateEnsure();
            release_fast(in);
            P.GILStateRelease(gil);
        }
        while (in->states.n) state_drop(in, in->states.n - 1);
        W.fmi2FreeInstance(in->inner);
    } else { /* pythonfmu's record (and the fast path's objects) are left alone on purpose: its Python objects
              * were released already */
        log_to(in->callbacks, in->name, fmi2Warning, "fmi2FreeInstance after fmi2Fatal: the instance's memory "
               "is left to the process (freeing it would release its Python objects a second time)");
    }
    in->magic = 0;
    free(in->states.items);
    logging_clear(&in->logging);
    free(in->name);
    free(in);
}

/* pythonfmu's extra export, forwarded for hosts that call it (it is also run at exit by the loader). */
EXPORT void finalizePythonInterpreter(void) {
    if (W.finalizePythonInterpreter) W.finalizePythonInterpreter();
}
