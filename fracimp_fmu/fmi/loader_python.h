/* What the native loaders of the pythonfmu FMUs share: loader.c (FMI 2.0, before pythonfmu 0.7.0's binary)
 * and loader3.c (FMI 3.0, before pythonfmu3 0.3.4's) include it. See loader.c for the why of each part:
 *
 * - the Python runtime: a host without Python gets the libpython recorded at build time, started without
 *   signal handlers, with the recorded home and sys.path (FRACIMP_PYTHON_LIBRARY, _HOME, _PATH); ready()
 *   loads it and then the version's pythonfmu binary (load_wrapper, defined by the including loader, with
 *   open_wrapper's dlopen: by absolute path, RTLD_LOCAL | RTLD_DEEPBIND | RTLD_NODELETE);
 * - one Python thread state per host thread (thread_state), deleted when the thread ends;
 * - the claims of fastpath.py (claim_begin; the including loader takes the claim), which find the slave
 *   object pythonfmu built for an instance;
 * - the FMU's token from <resources>/<bundle>/GUID (bundle_guid);
 * - what each instance keeps: the host's choice of logging (Logging), the FMU states it handed out (States).
 *
 * Python's C API is reached through dlsym: no Python headers, nothing linked but libdl/libpthread.
 */

#ifndef FRACIMP_LOADER_PYTHON_H
#define FRACIMP_LOADER_PYTHON_H

#define _GNU_SOURCE
#include <dirent.h>
#include <dlfcn.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <wchar.h>

#include "fracimp_loader_config.h"

#define EXPORT __attribute__((visibility("default")))

/* ---- the few Python C-API functions used (exported by CPython 3.9+), by dlsym ---- */
typedef void PyThreadState;
typedef void PyObject;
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
    /* the fast path's (without one of them every instance takes pythonfmu's path) */
    void (*GILStateRelease)(int);
    PyObject *(*Vectorcall)(PyObject *, PyObject *const *, size_t, PyObject *);
    PyObject *(*RunStringFlags)(const char *, int, PyObject *, PyObject *, void *);
    PyObject *(*EvalGetBuiltins)(void);
    PyObject *(*DictNew)(void);
    int (*DictSetItemString)(PyObject *, const char *, PyObject *);
    PyObject *(*DictGetItemString)(PyObject *, const char *);
    ptrdiff_t (*TupleSize)(PyObject *);
    PyObject *(*TupleGetItem)(PyObject *, ptrdiff_t);
    PyObject *(*ListNew)(ptrdiff_t);
    int (*ListSetItem)(PyObject *, ptrdiff_t, PyObject *);
    ptrdiff_t (*ListSize)(PyObject *);
    PyObject *(*ListGetItem)(PyObject *, ptrdiff_t);
    int (*ListSetSlice)(PyObject *, ptrdiff_t, ptrdiff_t, PyObject *);
    PyObject *(*FloatFromDouble)(double);
    double (*FloatAsDouble)(PyObject *);
    PyObject *(*LongFromLong)(long);
    long (*LongAsLong)(PyObject *);
    int (*ObjectIsTrue)(PyObject *);
    PyObject *(*ObjectGetAttrString)(PyObject *, const char *);
    PyObject *(*ObjectStr)(PyObject *);
    const char *(*UnicodeAsUTF8)(PyObject *);
    PyObject *(*ErrOccurred)(void);
    void (*ErrFetch)(PyObject **, PyObject **, PyObject **);
    void (*ErrNormalizeException)(PyObject **, PyObject **, PyObject **);
    void (*ErrClear)(void);
    void (*IncRef)(PyObject *);
    void (*DecRef)(PyObject *);
    PyObject *None;
} P;

static pthread_mutex_t g_lock = PTHREAD_MUTEX_INITIALIZER;
static int g_ready;                  /* Python and pythonfmu's binary are loaded */
static int g_started_python;         /* the loader initialised the interpreter (a host without Python) */
static int g_capi;                   /* the C-API of the fast path and the claims exists (Python 3.9+) */
static int g_fast;                   /* the fast path is on: g_capi and FRACIMP_LOADER_FASTPATH is not 0 */
static pthread_key_t g_thread_key;   /* the thread state the loader made for a thread, deleted at its end */
static char g_self[PATH_MAX];        /* this library's absolute path */
static char g_error[2 * PATH_MAX + 512];

/* ---- messages ---- */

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
    g_capi = (P.GILStateRelease = python_symbol(lib, "PyGILState_Release", 0)) &&
             (P.Vectorcall = python_symbol(lib, "PyObject_Vectorcall", 0)) && /* Python 3.9+ */
             (P.RunStringFlags = python_symbol(lib, "PyRun_StringFlags", 0)) &&
             (P.EvalGetBuiltins = python_symbol(lib, "PyEval_GetBuiltins", 0)) &&
             (P.DictNew = python_symbol(lib, "PyDict_New", 0)) &&
             (P.DictSetItemString = python_symbol(lib, "PyDict_SetItemString", 0)) &&
             (P.DictGetItemString = python_symbol(lib, "PyDict_GetItemString", 0)) &&
             (P.TupleSize = python_symbol(lib, "PyTuple_Size", 0)) &&
             (P.TupleGetItem = python_symbol(lib, "PyTuple_GetItem", 0)) &&
             (P.ListNew = python_symbol(lib, "PyList_New", 0)) &&
             (P.ListSetItem = python_symbol(lib, "PyList_SetItem", 0)) &&
             (P.ListSize = python_symbol(lib, "PyList_Size", 0)) &&
             (P.ListGetItem = python_symbol(lib, "PyList_GetItem", 0)) &&
             (P.ListSetSlice = python_symbol(lib, "PyList_SetSlice", 0)) &&
             (P.FloatFromDouble = python_symbol(lib, "PyFloat_FromDouble", 0)) &&
             (P.FloatAsDouble = python_symbol(lib, "PyFloat_AsDouble", 0)) &&
             (P.LongFromLong = python_symbol(lib, "PyLong_FromLong", 0)) &&
             (P.LongAsLong = python_symbol(lib, "PyLong_AsLong", 0)) &&
             (P.ObjectIsTrue = python_symbol(lib, "PyObject_IsTrue", 0)) &&
             (P.ObjectGetAttrString = python_symbol(lib, "PyObject_GetAttrString", 0)) &&
             (P.ObjectStr = python_symbol(lib, "PyObject_Str", 0)) &&
             (P.UnicodeAsUTF8 = python_symbol(lib, "PyUnicode_AsUTF8", 0)) &&
             (P.ErrOccurred = python_symbol(lib, "PyErr_Occurred", 0)) &&
             (P.ErrFetch = python_symbol(lib, "PyErr_Fetch", 0)) &&
             (P.ErrNormalizeException = python_symbol(lib, "PyErr_NormalizeException", 0)) &&
             (P.ErrClear = python_symbol(lib, "PyErr_Clear", 0)) &&
             (P.IncRef = python_symbol(lib, "Py_IncRef", 0)) &&
             (P.DecRef = python_symbol(lib, "Py_DecRef", 0)) &&
             (P.None = python_symbol(lib, "_Py_NoneStruct", 0));
    g_fast = g_capi && strcmp(env_or("FRACIMP_LOADER_FASTPATH", "1"), "0") != 0;
    return 0;
}


static int load_wrapper(void); /* the including loader's: opens and resolves its pythonfmu binary */

/* pythonfmu's binary next to this library (<this without .so><suffix>), by absolute path and so that its
 * references to its own symbols cannot bind to another FMU's; NULL with g_error set if it cannot be loaded. */
static void *open_wrapper(const char *suffix) {
    char path[PATH_MAX];
    size_t n = strlen(g_self);
    if (n < 4 || strcmp(g_self + n - 3, ".so") != 0 || n + strlen(suffix) + 1 > sizeof path) {
        set_error("cannot locate pythonfmu's binary next to", g_self);
        return NULL;
    }
    snprintf(path, sizeof path, "%.*s%s", (int)(n - 3), g_self, suffix);
    void *handle = dlopen(path, RTLD_NOW | RTLD_LOCAL | RTLD_DEEPBIND | RTLD_NODELETE);
    if (!handle) set_error("cannot load pythonfmu's binary", dlerror());
    return handle;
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

#define PY_FILE_INPUT 257 /* Py_file_input */
#define PY_VECTORCALL_ARGUMENTS_OFFSET ((size_t)1 << (8 * sizeof(size_t) - 1))

static PyObject *g_begin, *g_take; /* of the loader's copy of fastpath.py, run once (GIL held) */

/* The loader runs its own copy of fastpath.py (compiled in by the build): a claim can then be opened
 * before pythonfmu has imported any bundle, and every copy in the process shares the one registry. */
static int fastpath_functions(void) {
    if (g_take) return 1;
    PyObject *globals = P.DictNew(), *done = NULL;
    if (globals && P.DictSetItemString(globals, "__builtins__", P.EvalGetBuiltins()) == 0)
        done = P.RunStringFlags(FRACIMP_FASTPATH_SOURCE, PY_FILE_INPUT, globals, globals, NULL);
    PyObject *begin = done ? P.DictGetItemString(globals, "begin") : NULL;
    PyObject *take = done ? P.DictGetItemString(globals, "take") : NULL;
    if (begin && take && !g_take) { /* another thread may have run it meanwhile (the GIL can switch) */
        P.IncRef(begin);
        P.IncRef(take);
        g_begin = begin;
        g_take = take;
    }
    P.ErrClear();
    P.DecRef(done);
    P.DecRef(globals);
    if (!g_take) g_fast = g_capi = 0; /* this Python cannot run it: pythonfmu's path for everyone */
    return g_take != NULL;
}

/* fastpath.begin() before pythonfmu builds a slave on this thread (GIL held); 0 if it failed. */
static int claim_begin(void) {
    PyObject *r = fastpath_functions() ? P.Vectorcall(g_begin, NULL, 0, NULL) : NULL;
    P.ErrClear();
    P.DecRef(r);
    return r != NULL;
}

static const char *text_of(PyObject *o) { /* UTF-8 of a str, else NULL (no error left set) */
    const char *s = o && o != P.None ? P.UnicodeAsUTF8(o) : NULL;
    if (!s) P.ErrClear();
    return s;
}

static PyObject *attribute(PyObject *o, const char *name) {
    PyObject *a = P.ObjectGetAttrString(o, name);
    if (!a) P.ErrClear();
    return a;
}

/* The attribute (" guid=\"" in FMI 2.0, " instantiationToken=\"" in FMI 3.0) of <resources>/../modelDescription.xml
 * into guid (n bytes); "" if unreadable. */
static void model_description_guid(const char *resources, const char *attribute, char *guid, size_t n) {
    char path[PATH_MAX + 64];
    snprintf(path, sizeof path, "%s/../modelDescription.xml", resources);
    enum { HEAD = 1 << 16 }; /* the guid is an attribute of the root element, near the start */
    FILE *f = fopen(path, "rb");
    char *text = f ? malloc(HEAD) : NULL;
    size_t got = text ? fread(text, 1, HEAD - 1, f) : 0;
    if (f) fclose(f);
    if (!text) return;
    text[got] = '\0';
    size_t skip = strlen(attribute);
    const char *at = strstr(text, attribute), *end = at ? strchr(at + skip, '"') : NULL;
    if (end && (size_t)(end - at - skip) < n) snprintf(guid, n, "%.*s", (int)(end - at - skip), at + skip);
    free(text);
}

/* The FMU's GUID into guid (n bytes), from <resources>/<bundle>/GUID (written by the build: fmpy's
 * simulate_fmu, for one, unpacks no modelDescription.xml), else from the modelDescription.xml beside the
 * resources (a pythonfmu FMU given the loader by another build); "" if neither can be read. */
static void bundle_guid(const char *resources, const char *attribute, char *guid, size_t n) {
    guid[0] = '\0';
    DIR *dir = opendir(resources);
    for (struct dirent *e; dir && !*guid && (e = readdir(dir));) {
        if (e->d_name[0] == '.') continue;
        char path[PATH_MAX + 300];
        snprintf(path, sizeof path, "%s/%s/GUID", resources, e->d_name);
        FILE *f = fopen(path, "rb");
        if (!f) continue;
        size_t got = fread(guid, 1, n - 1, f);
        fclose(f);
        guid[got] = '\0';
        guid[strcspn(guid, "\r\n")] = '\0';
    }
    if (dir) closedir(dir);
    if (!*guid) model_description_guid(resources, attribute, guid, n);
}

/* ---- what each instance keeps: the host's choice of logging, the FMU states it handed out ---- */

typedef struct {
    int on;        /* the host's debug logging */
    size_t n;      /* and its categories (none: all) */
    char **names;
} Logging;

static void logging_clear(Logging *g) {
    for (size_t i = 0; i < g->n; i++) free(g->names[i]);
    free(g->names);
    g->names = NULL;
    g->n = 0;
}

/* The host's choice (SetDebugLogging); 0 if out of memory. */
static int logging_set(Logging *g, int on, size_t n, const char *const names[]) {
    logging_clear(g);
    g->on = on != 0;
    if (!on || !n || !names) return 1;
    if (!(g->names = calloc(n, sizeof *g->names))) return 0;
    for (size_t i = 0; i < n; i++) g->names[i] = strdup(names[i] ? names[i] : "");
    g->n = n;
    return 1;
}

/* A message below a warning reaches the host only if it logs and chose the category (or none). */
static int logging_wanted(const Logging *g, const char *category) {
    if (!g->on) return 0;
    if (!g->n) return 1;
    for (size_t i = 0; i < g->n; i++)
        if (category && strcmp(g->names[i], category) == 0) return 1;
    return 0;
}

typedef struct {
    void **items;
    size_t n, cap;
} States;

static size_t states_find(const States *s, const void *p) { /* s->n if p is NULL or not one of them */
    size_t i = 0;
    while (i < s->n && s->items[i] != p) i++;
    return p ? i : s->n;
}

static int states_add(States *s, void *p) { /* 0 if out of memory */
    if (s->n == s->cap) {
        size_t cap = s->cap ? 2 * s->cap : 8;
        void **grown = realloc(s->items, cap * sizeof *grown);
        if (!grown) return 0;
        s->items = grown;
        s->cap = cap;
    }
    s->items[s->n++] = p;
    return 1;
}

static void *states_remove(States *s, size_t i) {
    void *p = s->items[i];
    s->items[i] = s->items[--s->n];
    return p;
}

/* What a failed instantiation in a host without Python reports: the runtime the loader started. */
static void runtime_message(char *message, size_t n) {
    snprintf(message, n, "the Python runtime the FMU started: library %s, home %s, extra sys.path %s (override with "
             "FRACIMP_PYTHON_LIBRARY, FRACIMP_PYTHON_HOME, FRACIMP_PYTHON_PATH)",
             env_or("FRACIMP_PYTHON_LIBRARY", FRACIMP_PYTHON_LIBRARY),
             env_or("FRACIMP_PYTHON_HOME", env_or("PYTHONHOME", FRACIMP_PYTHON_HOME)),
             env_or("FRACIMP_PYTHON_PATH", FRACIMP_PYTHON_PATH));
}

#endif
