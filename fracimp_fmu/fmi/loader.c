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
 * The build (fracimp_fmu/fmi/loader.py) writes fracimp_loader_config.h with the recorded values.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <wchar.h>

#include "fracimp_loader_config.h"

#define EXPORT __attribute__((visibility("default")))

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

/* ---- the fmi2 functions forwarded to pythonfmu's binary: X(name, return type, (params), (args)) ---- */
#define FMI2_INSTANCE_CALLS(X) \
    X(fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]), (c, on, n, cat)) \
    FMI2_INSTANCE_CALLS_BUT_DEBUG_LOGGING(X)
#define FMI2_INSTANCE_CALLS_BUT_DEBUG_LOGGING(X) \
    X(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0, fmi2Boolean stopDef, \
                            fmi2Real stop), (c, tolDef, tol, t0, stopDef, stop)) \
    X(fmi2EnterInitializationMode, (fmi2Component c), (c)) \
    X(fmi2ExitInitializationMode, (fmi2Component c), (c)) \
    X(fmi2Terminate, (fmi2Component c), (c)) \
    X(fmi2Reset, (fmi2Component c), (c)) \
    X(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (c, vr, n, v)) \
    X(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (c, vr, n, v)) \
    X(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (c, vr, n, v)) \
    X(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (c, vr, n, v)) \
    X(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (c, vr, n, v)) \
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
    X(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu, \
                                     const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]), \
      (c, u, nu, z, nz, dv, dz)) \
    X(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, \
                                    const fmi2Integer order[], const fmi2Real v[]), (c, vr, n, order, v)) \
    X(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, \
                                     const fmi2Integer order[], fmi2Real v[]), (c, vr, n, order, v)) \
    X(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior), (c, t, h, noPrior)) \
    X(fmi2CancelStep, (fmi2Component c), (c)) \
    X(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (c, k, v)) \
    X(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (c, k, v)) \
    X(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (c, k, v)) \
    X(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (c, k, v)) \
    X(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (c, k, v))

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

/* ---- the few Python C-API functions used (stable ABI), by dlsym ---- */
typedef void PyThreadState;
static struct {
    int (*IsInitialized)(void);
    void (*InitializeEx)(int);
    void (*SetPythonHome)(const wchar_t *);
    void (*SetProgramName)(const wchar_t *);
    wchar_t *(*DecodeLocale)(const char *, size_t *);
    int (*RunSimpleString)(const char *);
    int (*GILStateEnsure)(void);
    PyThreadState *(*GILStateGetThisThreadState)(void);
    PyThreadState *(*EvalSaveThread)(void);
    void (*EvalRestoreThread)(PyThreadState *);
    void (*ThreadStateClear)(PyThreadState *);
    void (*ThreadStateDeleteCurrent)(void);
} P;

static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static int g_ready;                  /* Python and pythonfmu's binary are loaded */
static int g_started_python;         /* the loader initialised the interpreter (a host without Python) */
static pthread_key_t g_thread_key;   /* the thread state the loader made for a thread, deleted at its end */
static char g_self[PATH_MAX];        /* this library's absolute path */
static char g_error[2 * PATH_MAX + 512];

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

static void set_error(const char *what, const char *detail) {
    snprintf(g_error, sizeof g_error, "%s%s%s", what, detail ? ": " : "", detail ? detail : "");
}

/* ---- loading ---- */

__attribute__((constructor)) static void find_self(void) {
    /* At load time the host's working directory is the one it loaded us from (a relative path works). */
    Dl_info info;
    if (dladdr((void *)&find_self, &info) && info.dli_fname && realpath(info.dli_fname, g_self) == NULL)
        snprintf(g_self, sizeof g_self, "%s", info.dli_fname);
}

static void *python_symbol(void *lib, const char *name, int required) {
    void *p = dlsym(lib, name);
    if (!p && required) set_error("the Python runtime lacks", name);
    return p;
}

static const char *env_or(const char *name, const char *fallback) {
    const char *v = getenv(name);
    return v && *v ? v : fallback;
}

static void thread_end(void *state);

/* Hex of a string, for Python source that must hold any path. */
static char *hex(const char *s) {
    size_t n = strlen(s);
    char *out = malloc(2 * n + 1);
    if (!out) return NULL;
    for (size_t i = 0; i < n; i++) sprintf(out + 2 * i, "%02x", (unsigned char)s[i]);
    out[2 * n] = '\0';
    return out;
}

static int start_python(void *lib) {
    static wchar_t *home, *program;   /* Python keeps these pointers */
    const char *home_s = getenv("FRACIMP_PYTHON_HOME");
    if (!(home_s && *home_s)) home_s = getenv("PYTHONHOME") && *getenv("PYTHONHOME") ? NULL : FRACIMP_PYTHON_HOME;
    P.SetPythonHome = python_symbol(lib, "Py_SetPythonHome", 0);
    P.SetProgramName = python_symbol(lib, "Py_SetProgramName", 0);
    P.DecodeLocale = python_symbol(lib, "Py_DecodeLocale", 0);
    if (P.DecodeLocale && P.SetProgramName && *FRACIMP_PYTHON_PROGRAM) {
        program = P.DecodeLocale(FRACIMP_PYTHON_PROGRAM, NULL);
        if (program) P.SetProgramName(program);
    }
    if (home_s && *home_s) {
        if (P.DecodeLocale && P.SetPythonHome && (home = P.DecodeLocale(home_s, NULL)))
            P.SetPythonHome(home);
        else
            setenv("PYTHONHOME", home_s, 1);
    }
    P.InitializeEx(0); /* 0: no signal handlers, the host keeps its own */
    g_started_python = 1;
    char *paths = hex(env_or("FRACIMP_PYTHON_PATH", FRACIMP_PYTHON_PATH));
    if (!paths) return -1;
    char *code = malloc(strlen(paths) + 512);
    if (!code) { free(paths); return -1; }
    sprintf(code,
            "import os, sys\n"
            "for _p in os.fsdecode(bytes.fromhex('%s')).split(os.pathsep):\n"
            "    if _p and _p not in sys.path:\n"
            "        sys.path.append(_p)\n"
            "for _s in (sys.stdout, sys.stderr):\n"
            "    try:\n"
            "        _s.reconfigure(line_buffering=True, write_through=True)\n"
            "    except Exception:\n"
            "        pass\n"
            "del _p, _s\n",
            paths);
    int failed = P.RunSimpleString(code);
    free(code);
    free(paths);
    P.EvalSaveThread(); /* release the GIL: this thread keeps the main thread state */
    if (failed) set_error("could not set up sys.path of the Python runtime", NULL);
    return failed ? -1 : 0;
}

static int load_python(void) {
    void *lib = RTLD_DEFAULT;
    int (*is_initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (!is_initialized) { /* a host without Python: load the recorded runtime for everyone */
        const char *path = env_or("FRACIMP_PYTHON_LIBRARY", FRACIMP_PYTHON_LIBRARY);
        lib = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
        if (!lib && !getenv("FRACIMP_PYTHON_LIBRARY") && *FRACIMP_PYTHON_SONAME)
            lib = dlopen(FRACIMP_PYTHON_SONAME, RTLD_NOW | RTLD_GLOBAL);
        if (!lib) {
            char what[PATH_MAX + 200];
            snprintf(what, sizeof what, "cannot load the Python runtime %s (recorded when the FMU was built; "
                     "set FRACIMP_PYTHON_LIBRARY to a libpython" FRACIMP_PYTHON_VERSION " shared library)", path);
            set_error(what, dlerror());
            return -1;
        }
    }
    if (!(P.IsInitialized = python_symbol(lib, "Py_IsInitialized", 1)) ||
        !(P.InitializeEx = python_symbol(lib, "Py_InitializeEx", 1)) ||
        !(P.RunSimpleString = python_symbol(lib, "PyRun_SimpleString", 1)) ||
        !(P.GILStateEnsure = python_symbol(lib, "PyGILState_Ensure", 1)) ||
        !(P.GILStateGetThisThreadState = python_symbol(lib, "PyGILState_GetThisThreadState", 1)) ||
        !(P.EvalSaveThread = python_symbol(lib, "PyEval_SaveThread", 1)) ||
        !(P.EvalRestoreThread = python_symbol(lib, "PyEval_RestoreThread", 1)) ||
        !(P.ThreadStateClear = python_symbol(lib, "PyThreadState_Clear", 1)) ||
        !(P.ThreadStateDeleteCurrent = python_symbol(lib, "PyThreadState_DeleteCurrent", 1)))
        return -1;
    if (!P.IsInitialized() && start_python(lib) != 0) return -1;
    return 0;
}

static void at_exit(void) {
    /* Registered after pythonfmu's binary was loaded, so it runs before that binary's static destructor. */
    if (W.finalizePythonInterpreter) W.finalizePythonInterpreter();
}

static int load_wrapper(void) {
    char path[PATH_MAX];
    size_t n = strlen(g_self);
    if (n < 4 || strcmp(g_self + n - 3, ".so") != 0 || n + 16 > sizeof path) {
        set_error("cannot locate pythonfmu's binary next to", g_self);
        return -1;
    }
    snprintf(path, sizeof path, "%.*s.pythonfmu.so", (int)(n - 3), g_self);
    W.handle = dlopen(path, RTLD_NOW | RTLD_LOCAL | RTLD_DEEPBIND | RTLD_NODELETE);
    if (!W.handle) { set_error("cannot load pythonfmu's binary", dlerror()); return -1; }
    W.fmi2Instantiate = (instantiate_fn)dlsym(W.handle, "fmi2Instantiate");
    W.fmi2FreeInstance = (free_instance_fn)dlsym(W.handle, "fmi2FreeInstance");
    W.finalizePythonInterpreter = (void (*)(void))dlsym(W.handle, "finalizePythonInterpreter");
    int missing = !W.fmi2Instantiate || !W.fmi2FreeInstance;
#define RESOLVE(name, params, args) missing |= !(W.name = (name##_fn)dlsym(W.handle, #name));
    FMI2_INSTANCE_CALLS(RESOLVE)
    if (missing) { set_error("pythonfmu's binary lacks an fmi2 function", path); return -1; }
    atexit(at_exit);
    return 0;
}

static int ready(void) {
    if (__atomic_load_n(&g_ready, __ATOMIC_ACQUIRE)) return 1;
    pthread_mutex_lock(&g_lock);
    if (!g_ready) {
        /* Pin this library: a thread's state is deleted by code in here when the thread ends. */
        if (*g_self) dlopen(g_self, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
        static int key_made;
        if (!key_made) key_made = pthread_key_create(&g_thread_key, thread_end) == 0;
        if (key_made && load_python() == 0 && load_wrapper() == 0)
            __atomic_store_n(&g_ready, 1, __ATOMIC_RELEASE);
    }
    pthread_mutex_unlock(&g_lock);
    return g_ready;
}

/* ---- one Python thread state per host thread ---- */

static void thread_end(void *state) {
    if (!P.IsInitialized()) return; /* finalised by the host: the state went with the interpreter */
    P.EvalRestoreThread(state);
    P.ThreadStateClear(state);
    P.ThreadStateDeleteCurrent();
}

static inline void thread_state(void) {
    if (P.GILStateGetThisThreadState()) return; /* a Python thread, or one the loader gave a state */
    P.GILStateEnsure();                           /* a new state for this thread, with the GIL */
    pthread_setspecific(g_thread_key, P.EvalSaveThread());
}

/* ---- instances ---- */

#define MAGIC 0x46524143u /* "FRAC" */
typedef struct {
    uint32_t magic;
    int fatal;
    int error_logged;                    /* the FMU logged an error during the current call */
    int logging_on;                      /* the host's debug logging, and its categories (none: all) */
    size_t n_categories;
    char **categories;
    fmi2Component inner;
    const fmi2CallbackFunctions *callbacks; /* the host's */
    fmi2CallbackFunctions own;           /* what pythonfmu gets: our logger, environment = this record */
    char *name;
} Instance;

static void free_categories(Instance *in) {
    for (size_t i = 0; i < in->n_categories; i++) free(in->categories[i]);
    free(in->categories);
    in->categories = NULL;
    in->n_categories = 0;
}

static int category_chosen(const Instance *in, const char *category) {
    if (!in->n_categories) return 1;
    for (size_t i = 0; i < in->n_categories; i++)
        if (category && strcmp(in->categories[i], category) == 0) return 1;
    return 0;
}

/* pythonfmu's logger calls (messages are plain text used as a format, as pythonfmu passes them). */
static void own_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                       fmi2String message, ...) {
    Instance *in = env;
    if (status >= fmi2Error) in->error_logged = 1;
    const fmi2CallbackFunctions *f = in->callbacks;
    if (!f || !f->logger) return;
    if (status >= fmi2Warning || (in->logging_on && category_chosen(in, category)))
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
        snprintf(message, sizeof message, "%s refused: this instance returned fmi2Fatal earlier and is corrupt "
                 "(pythonfmu 0.7.0); free it and instantiate a new one", call);
        log_to(in->callbacks, in->name, fmi2Error, message);
        return NULL;
    }
    thread_state();
    return in;
}

#define FORWARD(name, params, args) \
    EXPORT fmi2Status name params { \
        Instance *in = usable(c, #name); \
        if (!in) return fmi2Error; \
        c = in->inner; \
        in->error_logged = 0; \
        fmi2Status status = W.name args; \
        if (status == fmi2Fatal) in->fatal = 1; \
        else if (in->error_logged && status < fmi2Error) status = fmi2Error; \
        return status; \
    }
FMI2_INSTANCE_CALLS_BUT_DEBUG_LOGGING(FORWARD)

/* The host's choice of debug logging is the loader's filter; pythonfmu keeps logging everything. */
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    Instance *in = usable(c, "fmi2SetDebugLogging");
    if (!in) return fmi2Error;
    free_categories(in);
    in->logging_on = on != 0;
    if (on && n && cat) {
        in->categories = calloc(n, sizeof *in->categories);
        if (!in->categories) return fmi2Error;
        for (size_t i = 0; i < n; i++) in->categories[i] = strdup(cat[i] ? cat[i] : "");
        in->n_categories = n;
    }
    return fmi2OK;
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }

EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                     const fmi2CallbackFunctions *callbacks, fmi2Boolean visible,
                                     fmi2Boolean loggingOn) {
    if (!ready()) {
        log_to(callbacks, name, fmi2Fatal, g_error);
        return NULL;
    }
    Instance *in = calloc(1, sizeof *in);
    if (!in) return NULL;
    in->callbacks = callbacks;
    in->logging_on = loggingOn != 0;
    if (callbacks) in->own = *callbacks;
    in->own.logger = own_logger;
    in->own.componentEnvironment = in;
    thread_state();
    in->inner = W.fmi2Instantiate(name, type, guid, resources, &in->own, visible, 1);
    if (!in->inner) {
        if (g_started_python) {
            char message[3 * PATH_MAX];
            snprintf(message, sizeof message, "the Python runtime the FMU started: library %s, home %s, extra "
                     "sys.path %s (override with FRACIMP_PYTHON_LIBRARY, FRACIMP_PYTHON_HOME, FRACIMP_PYTHON_PATH)",
                     env_or("FRACIMP_PYTHON_LIBRARY", FRACIMP_PYTHON_LIBRARY),
                     env_or("FRACIMP_PYTHON_HOME", env_or("PYTHONHOME", FRACIMP_PYTHON_HOME)),
                     env_or("FRACIMP_PYTHON_PATH", FRACIMP_PYTHON_PATH));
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
    if (!in->fatal) {
        thread_state();
        W.fmi2FreeInstance(in->inner);
    } else { /* pythonfmu's record is left alone on purpose: its Python objects were released already */
        log_to(in->callbacks, in->name, fmi2Warning, "fmi2FreeInstance after fmi2Fatal: the instance's memory "
               "is left to the process (freeing it would release its Python objects a second time)");
    }
    in->magic = 0;
    free_categories(in);
    free(in->name);
    free(in);
}

/* pythonfmu's extra export, forwarded for hosts that call it (it is also run at exit by the loader). */
EXPORT void finalizePythonInterpreter(void) {
    if (W.finalizePythonInterpreter) W.finalizePythonInterpreter();
}
