/* FMI 2.0 co-simulation plumbing of the standalone FMUs of fracimp-fmu, written once for every model.
 *
 * The model (model.c, generated from the Python cores) supplies its variables, its parameter checks
 * and its tick; this file supplies the FMI functions around them, shaped like the Modelica Reference
 * FMUs: every function checks its instance, pointers, value references, call order and buffer sizes,
 * logs what is wrong and returns fmi2Error (NULL from fmi2Instantiate), and applies nothing then.
 *
 * Errors (as the Python FMUs, DESIGN.md and the project's decisions):
 *   - argument errors (NULL pointers and arrays, unknown value references, a variable of another type or
 *     one that cannot be set (an output),
 *     a GUID or interface type that is not ours, an FMU state this instance never handed out or freed,
 *     a short buffer, bytes that are not a state of this model): fmi2Error, nothing applied, the
 *     instance stays usable;
 *   - value and call-order errors (a non-finite input, a parameter outside its range, a fixed parameter
 *     set after initialisation, a call out of order): fmi2Error, nothing applied, and the error is kept:
 *     every fmi2DoStep then refuses with it until fmi2Reset or fmi2SetFMUstate with a good state;
 *   - a step that does not continue the last one, or with h outside its range: refused, fmi2Error, the
 *     state unchanged.
 * Messages go to the logger with every '%' doubled (it takes a printf format). Errors are logged with
 * logging off too.
 *
 * Ticks (tick cores): fast ticks at t0 + k FAST_PERIOD; the instance counts the ticks it ran (is[0]);
 * fmi2DoStep(t, h) runs ticks is[0] .. k_end - 1 with k_end = max(is[0], ceil((t + h - t0) / FAST_PERIOD
 * - TICK_TOL)); a t more than TICK_TOL FAST_PERIOD away from the instance's own time is refused.
 *
 * Memory: fmi2Instantiate and fmi2GetFMUstate / fmi2DeSerializeFMUstate allocate (calloc), and the
 * memory the parameters size (ModelData.dyn) and the text buffer are the host's (allocateMemory /
 * freeMemory, else calloc / free), sized at fmi2ExitInitializationMode and fmi2SetFMUstate, freed at
 * fmi2Reset, fmi2FreeFMUstate and fmi2FreeInstance; nothing else allocates, fmi2DoStep never.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fracimp_model.h"
#include "fmi2_api.h"
#include "blocks.h"

static const char *const PHASE_NAMES[] = {"instantiated", "initialization mode", "step mode", "terminated"};

#define INSTANCE_MAGIC 0x46524143494d5031ULL /* "FRACIMP1" */
#define STATE_MAGIC 0x46524143494d5353ULL
static const char SERIAL_TAG[8] = {'F', 'R', 'A', 'C', 'I', 'M', 'P', 'S'};
#define GUID_FIELD 64
/* bytes of a serialised state: SERIAL_BASE and its dynamic memory */
#define SERIAL_BASE (sizeof SERIAL_TAG + GUID_FIELD + 8 + sizeof(ModelData) + 8)
#define SERIAL_SIZE(d) (SERIAL_BASE + (d)->n_dyn * sizeof(double))

typedef struct StateBlock {
    unsigned long long magic;
    struct StateBlock *next;
    ModelData d;
} StateBlock;

typedef struct {
    unsigned long long magic;
    char *name;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    fmi2CallbackAllocateMemory allocate; /* the host's, or NULL: calloc */
    fmi2CallbackFreeMemory release;
    int logging;
    int logged_error; /* an error was logged during the current call */
    StateBlock *states; /* the FMU states this instance handed out and has not freed */
    ModelData d;
    char msg[FRACIMP_MESSAGE_SIZE];
    char *text; /* a calculated parameter's text (fracimp_text), text_size bytes */
    size_t text_size;
} Instance;

/* ------------------------------------------------------------------------------------------ logging */

/* The logger takes a printf format: the message goes as one with every '%' doubled (and no argument),
 * so that a host that formats it and a host that prints it as is both show the text. */
static void emit(Instance *in, fmi2Status status, const char *category) {
    char safe[2 * FRACIMP_MESSAGE_SIZE];
    size_t i, j = 0;
    if (!in->logger || !(in->logging || status >= fmi2Warning)) return;
    for (i = 0; in->msg[i] && j + 2 < sizeof safe; i++) {
        if (in->msg[i] == '%') safe[j++] = '%';
        safe[j++] = in->msg[i];
    }
    safe[j] = '\0';
    in->logger(in->env, in->name, status, category, safe);
}

static void log_error(Instance *in, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(in->msg, sizeof in->msg, fmt, ap);
    va_end(ap);
    in->logged_error = 1;
    emit(in, fmi2Error, "logStatusError");
}

/* Log an error and keep it: every later fmi2DoStep refuses with it. */
static void keep_error(Instance *in, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(in->msg, sizeof in->msg, fmt, ap);
    va_end(ap);
    in->logged_error = 1;
    emit(in, fmi2Error, "logStatusError");
    if (!in->d.kept) {
        in->d.kept = 1;
        memcpy(in->d.error, in->msg, sizeof in->d.error);
    }
}

static Instance *instance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!in || in->magic != INSTANCE_MAGIC) return NULL;
    in->logged_error = 0;
    return in;
}

static fmi2Status done(Instance *in) { return in->logged_error ? fmi2Error : fmi2OK; }

static fmi2Status null_argument(Instance *in, const char *function, const char *argument) {
    log_error(in, "%s: %s must not be NULL", function, argument);
    return fmi2Error;
}

static fmi2Status out_of_order(Instance *in, const char *function, const char *allowed) {
    keep_error(in, "%s called in %s; it is allowed only in %s", function, PHASE_NAMES[in->d.phase], allowed);
    return fmi2Error;
}

/* ------------------------------------------------------------------------------- memory */

/* n zeroed objects of size bytes from the host (FMI 2.0 allocateMemory), else calloc. */
static void *get_memory(Instance *in, size_t n, size_t size) {
    return in->allocate && in->release ? in->allocate(n, size) : calloc(n, size);
}

static void put_memory(Instance *in, void *p) {
    if (!p) return;
    if (in->allocate && in->release)
        in->release(p);
    else
        free(p);
}

/* d->dyn sized for n doubles (new memory is zeroed); 0, or 1 when out of memory (d unchanged). */
static int size_dynamic(Instance *in, ModelData *d, size_t n) {
    double *p = NULL;
    if (d->n_dyn == n) return 0;
    if (n) {
        p = (double *)get_memory(in, n, sizeof *p);
        if (!p) return 1;
    }
    put_memory(in, d->dyn);
    d->dyn = p;
    d->n_dyn = n;
    return 0;
}

/* The text buffer at least n bytes; 0, or 1 when out of memory (unchanged). */
static int size_text(Instance *in, size_t n) {
    char *p;
    if (n <= in->text_size) return 0;
    p = (char *)get_memory(in, n, 1);
    if (!p) return 1;
    put_memory(in, in->text);
    in->text = p;
    in->text_size = n;
    return 0;
}

/* *to = *from with a copy of from's dynamic memory in to's own; 0, or 1 when out of memory (to unchanged). */
static int copy_data(Instance *in, ModelData *to, const ModelData *from) {
    double *own;
    if (size_dynamic(in, to, from->n_dyn)) return 1;
    own = to->dyn;
    *to = *from;
    to->dyn = own;
    if (from->n_dyn) memcpy(own, from->dyn, from->n_dyn * sizeof *own);
    return 0;
}

#define OUT_OF_MEMORY "%s: cannot allocate %.0f bytes for " DYNAMIC_WHAT " (%.0f doubles) and the text of " \
    "the calculated parameters (%.0f bytes)"
#define OUT_OF_MEMORY_ARGS(function, doubles, text) \
    function, (double)((doubles) * sizeof(double) + (text)), (double)(doubles), (double)(text)

static void out_of_memory(Instance *in, const char *function, size_t doubles, size_t text) {
    log_error(in, OUT_OF_MEMORY, OUT_OF_MEMORY_ARGS(function, doubles, text));
}

/* ------------------------------------------------------------------------------- life cycle */

static void set_defaults(ModelData *d) {
    size_t i;
    memset(d, 0, sizeof *d);
    d->phase = P_INSTANTIATED;
    for (i = 0; i < fracimp_n_variables; i++) {
        const VarInfo *v = &fracimp_variables[i];
        if (v->kind == K_INPUT) d->inputs[v->index] = v->value;
        if (v->kind == K_PARAM) d->params[v->index] = v->value;
    }
    fracimp_reset_state(d);
}

ModelData *fracimp_instance_data(void *c) {
    Instance *in = instance(c);
    return in ? &in->d : NULL;
}

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                          fmi2String fmuResourceLocation,
                                          const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                                          fmi2Boolean loggingOn) {
    Instance probe, *in;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->logger) return NULL; /* nobody to tell */
    memset(&probe, 0, sizeof probe);
    probe.logger = functions->logger;
    probe.env = functions->componentEnvironment;
    probe.name = (char *)(instanceName ? instanceName : "");
    if (!instanceName) {
        log_error(&probe, "fmi2Instantiate: instanceName must not be NULL");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        log_error(&probe, "fmi2Instantiate: fmuType = %d: " MODEL_NAME " is a co-simulation FMU only "
                  "(fmi2CoSimulation = 1)", (int)fmuType);
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        log_error(&probe, "fmi2Instantiate: fmuGUID = %s does not match this binary's GUID " MODEL_GUID,
                  fmuGUID ? fmuGUID : "NULL");
        return NULL;
    }
    in = (Instance *)calloc(1, sizeof *in);
    if (in) in->name = (char *)malloc(strlen(instanceName) + 1);
    if (!in || !in->name) {
        free(in);
        log_error(&probe, "fmi2Instantiate: out of memory");
        return NULL;
    }
    strcpy(in->name, instanceName);
    in->magic = INSTANCE_MAGIC;
    in->logger = functions->logger;
    in->env = functions->componentEnvironment;
    in->allocate = functions->allocateMemory;
    in->release = functions->freeMemory;
    in->logging = loggingOn ? 1 : 0;
    if (size_text(in, TEXT_SIZE)) {
        log_error(in, "fmi2Instantiate: out of memory");
        free(in->name);
        free(in);
        return NULL;
    }
    set_defaults(&in->d);
    return in;
}

FMI2_Export void fmi2FreeInstance(fmi2Component c) {
    Instance *in = instance(c);
    StateBlock *s, *next;
    if (!in) return;
    for (s = in->states; s; s = next) {
        next = s->next;
        s->magic = 0;
        put_memory(in, s->d.dyn);
        free(s);
    }
    put_memory(in, in->d.dyn);
    put_memory(in, in->text);
    in->magic = 0;
    free(in->name);
    free(in);
}

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                           const fmi2String categories[]) {
    static const char *const known[] = {"logStatusError", "logStatusWarning", "logAll"};
    Instance *in = instance(c);
    size_t i, j;
    if (!in) return fmi2Error;
    if (nCategories > 0 && !categories) return null_argument(in, "fmi2SetDebugLogging", "categories");
    for (i = 0; i < nCategories; i++) {
        int found = 0;
        if (!categories[i]) return null_argument(in, "fmi2SetDebugLogging", "a category");
        for (j = 0; j < sizeof known / sizeof known[0]; j++) found |= strcmp(categories[i], known[j]) == 0;
        if (!found) {
            log_error(in, "fmi2SetDebugLogging: unknown log category %s (known: logStatusError, "
                      "logStatusWarning, logAll)", categories[i]);
            return fmi2Error;
        }
    }
    in->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                           fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *in = instance(c);
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (!in) return fmi2Error;
    if (in->d.phase != P_INSTANTIATED) return out_of_order(in, "fmi2SetupExperiment", "instantiated");
    if (!isfinite(startTime)) {
        keep_error(in, "fmi2SetupExperiment: startTime = %.17g s must be finite", startTime);
        return fmi2Error;
    }
    in->d.t0 = startTime;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *in = instance(c);
    if (!in) return fmi2Error;
    if (in->d.phase != P_INSTANTIATED) return out_of_order(in, "fmi2EnterInitializationMode", "instantiated");
    in->d.phase = P_INITIALIZATION;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *in = instance(c);
    char why[FRACIMP_MESSAGE_SIZE];
    if (!in) return fmi2Error;
    if (in->d.phase != P_INITIALIZATION)
        return out_of_order(in, "fmi2ExitInitializationMode", "initialization mode");
    in->d.phase = P_STEP;
    in->d.t_next = in->d.t0;
    in->d.h_prev = 0.0;
    if (!in->d.kept) { /* the memory the parameters size, before the coefficients that go into it */
        size_t n = fracimp_dynamic_size(&in->d), text = fracimp_text_size(&in->d);
        if (size_dynamic(in, &in->d, n) || size_text(in, text))
            keep_error(in, OUT_OF_MEMORY, OUT_OF_MEMORY_ARGS("fmi2ExitInitializationMode", n, text));
    }
    fracimp_reset_state(&in->d);
    if (!in->d.kept && fracimp_prepare(&in->d, why, sizeof why))
        keep_error(in, "fmi2ExitInitializationMode: invalid parameter: %s", why);
    else
        in->d.prepared = !in->d.kept;
    return done(in);
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *in = instance(c);
    if (!in) return fmi2Error;
    if (in->d.phase != P_STEP) return out_of_order(in, "fmi2Terminate", "step mode");
    in->d.phase = P_TERMINATED;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component c) {
    Instance *in = instance(c);
    if (!in) return fmi2Error;
    size_dynamic(in, &in->d, 0); /* freed; sized again at initialisation */
    set_defaults(&in->d);
    return fmi2OK;
}

/* ------------------------------------------------------------------------------- getters and setters */

static const char *const TYPE_NAMES[] = {"Real", "Integer", "Boolean", "String"};

static const VarInfo *lookup(Instance *in, const char *function, fmi2ValueReference vr, int type) {
    if (vr >= fracimp_n_variables || fracimp_variables[vr].type != type) {
        log_error(in, "%s: value reference %u is not a variable of type %s of this FMU", function,
                  (unsigned)vr, TYPE_NAMES[type]);
        return NULL;
    }
    return &fracimp_variables[vr];
}

static double number_of(const ModelData *d, const VarInfo *v) {
    switch (v->kind) {
    case K_INPUT: return d->inputs[v->index];
    case K_OUTPUT: return d->outputs[v->index];
    case K_PARAM: return d->params[v->index];
    default: return v->value;
    }
}

static fmi2Status get_numbers(fmi2Component c, const char *function, int type, const fmi2ValueReference vr[],
                              size_t nvr, fmi2Real *reals, fmi2Integer *ints) {
    Instance *in = instance(c);
    size_t i;
    if (!in) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (!vr) return null_argument(in, function, "vr");
    if (!reals && !ints) return null_argument(in, function, "value");
    for (i = 0; i < nvr; i++) {
        const VarInfo *v = lookup(in, function, vr[i], type);
        double x = v ? number_of(&in->d, v) : (type == V_REAL ? NAN : 0.0);
        if (reals) reals[i] = x;
        else ints[i] = (fmi2Integer)x;
    }
    return done(in);
}

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Instance *in = (Instance *)c;
    size_t i;
    /* the hot path: outputs and inputs of a running instance */
    if (in && in->magic == INSTANCE_MAGIC && vr && value) {
        for (i = 0; i < nvr; i++) {
            const VarInfo *v;
            if (vr[i] >= fracimp_n_variables) break;
            v = &fracimp_variables[vr[i]];
            if (v->kind == K_OUTPUT) value[i] = in->d.outputs[v->index];
            else if (v->kind == K_INPUT) value[i] = in->d.inputs[v->index];
            else break;
        }
        if (i == nvr) return fmi2OK;
    }
    return get_numbers(c, "fmi2GetReal", V_REAL, vr, nvr, value, NULL);
}

FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Integer value[]) {
    return get_numbers(c, "fmi2GetInteger", V_INTEGER, vr, nvr, NULL, value);
}

FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Boolean value[]) {
    Instance *in = instance(c);
    size_t i;
    if (!in) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (!vr) return null_argument(in, "fmi2GetBoolean", "vr");
    if (!value) return null_argument(in, "fmi2GetBoolean", "value");
    for (i = 0; i < nvr; i++) {
        lookup(in, "fmi2GetBoolean", vr[i], V_BOOLEAN); /* these models have no Boolean variables */
        value[i] = fmi2False;
    }
    return done(in);
}

FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     fmi2String value[]) {
    Instance *in = instance(c);
    size_t i;
    if (!in) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (!vr) return null_argument(in, "fmi2GetString", "vr");
    if (!value) return null_argument(in, "fmi2GetString", "value");
    for (i = 0; i < nvr; i++) {
        const VarInfo *v = lookup(in, "fmi2GetString", vr[i], V_STRING);
        value[i] = !v ? "" : v->kind == K_CALCULATED ? fracimp_text(&in->d, v, in->text, in->text_size)
                   : v->kind == K_PARAM ? v->choices[(int)in->d.params[v->index]] : v->text;
    }
    return done(in);
}

/* x with the fewest digits (up to 17) that read back as x: 0.8, not 0.80000000000000004 */
static const char *shortest(char buf[32], double x) {
    int digits;
    for (digits = 15; digits < 17; digits++) {
        sprintf(buf, "%.*g", digits, x);
        if (strtod(buf, NULL) == x) return buf;
    }
    sprintf(buf, "%.17g", x);
    return buf;
}

static void format_range(const VarInfo *v, char *out, size_t size) {
    char lo[32], hi[32];
    if (isinf(v->lo)) sprintf(lo, "-inf");
    else shortest(lo, v->lo);
    if (isinf(v->hi)) sprintf(hi, "inf");
    else shortest(hi, v->hi);
    snprintf(out, size, "%s%s, %s%s", v->lo_closed ? "[" : "(", lo, hi, v->hi_closed ? "]" : ")");
}

/* The index of text among the choices of v, or -1. */
static int choice(const VarInfo *v, const char *text) {
    int i;
    for (i = 0; v->choices[i]; i++)
        if (strcmp(v->choices[i], text) == 0) return i;
    return -1;
}

/* Check one value for a variable; 0 if it may be applied (else the error is logged, kept if a value
 * or call-order error). */
static int check_value(Instance *in, const char *function, const VarInfo *v, double x, const char *text) {
    char range[100], value[32], built[32];
    shortest(value, x);
    switch (v->kind) {
    case K_INPUT:
        if (in->d.phase == P_TERMINATED) break;
        if (!isfinite(x) || !(v->lo_closed ? x >= v->lo : x > v->lo) || !(v->hi_closed ? x <= v->hi : x < v->hi)) {
            format_range(v, range, sizeof range);
            keep_error(in, "%s: input %s = %s [%s] is outside the allowed range %s (it must be finite); "
                       "the value was not applied", function, v->name, value, v->unit, range);
            return 1;
        }
        return 0;
    case K_PARAM:
        if (in->d.phase != P_INSTANTIATED && in->d.phase != P_INITIALIZATION) {
            keep_error(in, "%s: parameter %s is fixed: it can be set only before fmi2ExitInitializationMode "
                       "(the FMU is in %s); the value %s was not applied", function, v->name,
                       PHASE_NAMES[in->d.phase], value);
            return 1;
        }
        if (text) {
            char allowed[FRACIMP_MESSAGE_SIZE / 2];
            size_t n = 0;
            int i;
            if (choice(v, text) >= 0) return 0;
            allowed[0] = '\0';
            for (i = 0; v->choices[i]; i++) {
                n = fracimp_append(allowed, sizeof allowed, n, i ? ", " : "");
                n = fracimp_append(allowed, sizeof allowed, n, v->choices[i]);
            }
            keep_error(in, "%s: parameter %s = '%s' must be one of %s; the value was not applied", function,
                       v->name, text, allowed);
            return 1;
        }
        format_range(v, range, sizeof range);
        if (!isfinite(x)) {
            keep_error(in, "%s: parameter %s = %s must be finite, in the allowed range %s; the value was "
                       "not applied", function, v->name, value, range);
            return 1;
        }
        if (!(v->lo_closed ? x >= v->lo : x > v->lo) || !(v->hi_closed ? x <= v->hi : x < v->hi)) {
            keep_error(in, "%s: parameter %s = %s %s is outside the allowed range %s; the value was not "
                       "applied", function, v->name, value, v->unit, range);
            return 1;
        }
        return 0;
    case K_CONST:
        if (text ? strcmp(text, v->text) == 0 : x == v->value) return 0; /* the value it has: harmless */
        if (text)
            keep_error(in, "%s: %s = '%s' is not available: this standalone FMU was built with %s = '%s' "
                       "(its filters are made at build time); rebuild it: fracimp build " REBUILD_OPTIONS " --set "
                       MODEL_NAME ".%s=VALUE", function, v->name, text, v->name, v->text, v->name);
        else
            keep_error(in, "%s: %s = %s is not available: this standalone FMU was built with %s = %s "
                       "(its filters are made at build time); rebuild it: fracimp build " REBUILD_OPTIONS " --set "
                       MODEL_NAME ".%s=%s", function, v->name, value, v->name, shortest(built, v->value), v->name,
                       value);
        return 1;
    default:
        break;
    }
    if (v->kind == K_INPUT)
        keep_error(in, "%s: %s cannot be set after fmi2Terminate; the value was not applied", function, v->name);
    else /* an argument error: the instance stays usable */
        log_error(in, "%s: %s %s cannot be set; the value was not applied", function,
                  v->kind == K_OUTPUT ? "output" : "calculated parameter", v->name);
    return 1;
}

/* A Set call is all or nothing: every value is checked before any is applied. */
static fmi2Status set_values(fmi2Component c, const char *function, int type, const fmi2ValueReference vr[],
                             size_t nvr, const fmi2Real *reals, const fmi2Integer *ints,
                             const fmi2Boolean *bools, const fmi2String *texts) {
    Instance *in = instance(c);
    size_t i;
    int params = 0;
    if (!in) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (!vr) return null_argument(in, function, "vr");
    if (!reals && !ints && !bools && !texts) return null_argument(in, function, "value");
    for (i = 0; i < nvr; i++) {
        const VarInfo *v = lookup(in, function, vr[i], type);
        double x = reals ? reals[i] : ints ? (double)ints[i] : bools ? (double)bools[i] : 0.0;
        if (!v) return fmi2Error;
        if (texts && !texts[i]) return null_argument(in, function, "a value");
        if (check_value(in, function, v, x, texts ? texts[i] : NULL)) return fmi2Error;
    }
    for (i = 0; i < nvr; i++) {
        const VarInfo *v = &fracimp_variables[vr[i]];
        double x = reals ? reals[i] : ints ? (double)ints[i] : 0.0;
        if (texts && v->kind == K_PARAM) x = (double)choice(v, texts[i]);
        if (v->kind == K_INPUT) in->d.inputs[v->index] = x;
        if (v->kind == K_PARAM) {
            in->d.params[v->index] = x;
            params = 1;
        }
    }
    if (params) fracimp_reset_state(&in->d); /* the outputs shown before initialisation */
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   const fmi2Real value[]) {
    Instance *in = (Instance *)c;
    size_t i;
    /* the hot path: finite inputs of a running instance */
    if (in && in->magic == INSTANCE_MAGIC && vr && value && in->d.phase == P_STEP) {
        for (i = 0; i < nvr; i++) {
            const VarInfo *v;
            if (vr[i] >= fracimp_n_variables) break;
            v = &fracimp_variables[vr[i]];
            if (v->kind != K_INPUT || !isfinite(value[i]) || !(v->lo_closed ? value[i] >= v->lo : value[i] > v->lo)
                || !(v->hi_closed ? value[i] <= v->hi : value[i] < v->hi))
                break;
        }
        if (i == nvr) {
            for (i = 0; i < nvr; i++) in->d.inputs[fracimp_variables[vr[i]].index] = value[i];
            return fmi2OK;
        }
    }
    return set_values(c, "fmi2SetReal", V_REAL, vr, nvr, value, NULL, NULL, NULL);
}

FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Integer value[]) {
    return set_values(c, "fmi2SetInteger", V_INTEGER, vr, nvr, NULL, value, NULL, NULL);
}

FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Boolean value[]) {
    return set_values(c, "fmi2SetBoolean", V_BOOLEAN, vr, nvr, NULL, NULL, value, NULL);
}

FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     const fmi2String value[]) {
    return set_values(c, "fmi2SetString", V_STRING, vr, nvr, NULL, NULL, NULL, value);
}

/* ------------------------------------------------------------------------------------------- steps */

static fmi2Status refuse(Instance *in, double t, double h, const char *reason) {
    log_error(in, "fmi2DoStep(t = %.17g s, h = %.17g s): %s; the step was not taken", t, h, reason);
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *in = instance(c);
    ModelData *d;
    char why[FRACIMP_MESSAGE_SIZE];
    size_t i;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!in) return fmi2Error;
    d = &in->d;
    if (d->phase != P_STEP) {
        log_error(in, "fmi2DoStep(t = %.17g s, h = %.17g s) called in %s; it is allowed only in step mode "
                  "(after fmi2ExitInitializationMode); the step was not taken%s%s", t, h, PHASE_NAMES[d->phase],
                  d->kept ? "; earlier error: " : "", d->kept ? d->error : "");
        return fmi2Error;
    }
    if (d->kept) {
        log_error(in, "fmi2DoStep(t = %.17g s, h = %.17g s): refused because of an earlier error: %s", t, h,
                  d->error);
        return fmi2Error;
    }
#if MULTIRATE
    {
        const double max_h = (double)MAX_TICKS_PER_STEP * FAST_PERIOD;
        double k_end_d;
        int64_t k, k_end;
        if (!isfinite(t)) return refuse(in, t, h, "the time t must be finite");
        if (!(h > 0.0 && h <= max_h)) {
            snprintf(why, sizeof why, "h is outside the allowed range (0, %.17g] s (at most %d fast ticks of "
                     "%.17g s; finite)", max_h, MAX_TICKS_PER_STEP, FAST_PERIOD);
            return refuse(in, t, h, why);
        }
        if (fabs(t - d->t_next) > TICK_TOL * FAST_PERIOD) {
            snprintf(why, sizeof why, "the step must start where the last one ended, at t = %.17g s (or at a "
                     "restored FMU state), not at t = %.17g s", d->t_next, t);
            return refuse(in, t, h, why);
        }
        k_end_d = ceil((t + h - d->t0) / FAST_PERIOD - TICK_TOL);
        if (!(k_end_d - (double)d->is[0] <= (double)MAX_TICKS_PER_STEP)) {
            snprintf(why, sizeof why, "the step spans more than %d fast ticks", MAX_TICKS_PER_STEP);
            return refuse(in, t, h, why);
        }
        k_end = (int64_t)k_end_d;
        for (k = d->is[0]; k < k_end; k++) {
            int sample = k % RATE_RATIO == 0;
            if (sample) memcpy(d->held, d->inputs, sizeof d->held);
            fracimp_tick(d, sample, d->held, d->outputs);
            d->is[0] = k + 1;
        }
    }
#else
    {
        double gap = fabs(t - d->t_next);
        double ulp = nextafter(fabs(d->t_next), INFINITY) - fabs(d->t_next);
        if (!isfinite(t)) return refuse(in, t, h, "the time t must be finite");
        if (!(h > 0.0 && h <= MAX_STEP)) {
            snprintf(why, sizeof why, "h is outside the allowed range (0, %.17g] s", MAX_STEP);
            return refuse(in, t, h, why);
        }
        if (t != d->t_next && gap > CONTINUITY_TOL * d->h_prev && gap > 8 * ulp) {
            snprintf(why, sizeof why, "the step must start where the last one ended, at t = %.17g s (or at a "
                     "restored FMU state), not at t = %.17g s", d->t_next, t);
            return refuse(in, t, h, why);
        }
        fracimp_step(d, h, d->inputs, d->outputs);
    }
#endif
    d->t_next = t + h;
    d->h_prev = h;
    for (i = 0; i < N_OUTPUTS; i++) {
        if (!isfinite(d->outputs[i])) {
            size_t j;
            for (j = 0; j < fracimp_n_variables; j++)
                if (fracimp_variables[j].kind == K_OUTPUT && fracimp_variables[j].index == (int)i) break;
            keep_error(in, "fmi2DoStep(t = %.17g s, h = %.17g s): output %s became %.17g: the model diverged "
                       "(unstable loop or filter)", t, h, fracimp_variables[j].name, d->outputs[i]);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c) {
    Instance *in = instance(c);
    if (!in) return fmi2Error;
    log_error(in, "fmi2CancelStep: steps complete synchronously; there is nothing to cancel");
    return fmi2Error;
}

static fmi2Status no_status(fmi2Component c, const char *function, const void *value) {
    Instance *in = instance(c);
    if (!in) return fmi2Error;
    if (!value) return null_argument(in, function, "value");
    log_error(in, "%s: this status kind is not provided (steps complete synchronously)", function);
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    return no_status(c, "fmi2GetStatus", value);
}

FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    return no_status(c, "fmi2GetIntegerStatus", value);
}

FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    return no_status(c, "fmi2GetStringStatus", value);
}

FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *in = instance(c);
    if (!in) return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return no_status(c, "fmi2GetRealStatus", value);
    if (!value) return null_argument(in, "fmi2GetRealStatus", "value");
    *value = in->d.t_next;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Instance *in = instance(c);
    if (!in) return fmi2Error;
    if (s != fmi2Terminated) return no_status(c, "fmi2GetBooleanStatus", value);
    if (!value) return null_argument(in, "fmi2GetBooleanStatus", "value");
    *value = fmi2False; /* these FMUs never end a simulation themselves */
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[], const fmi2Real value[]) {
    Instance *in = instance(c);
    (void)vr, (void)nvr, (void)order, (void)value;
    if (!in) return fmi2Error;
    log_error(in, "fmi2SetRealInputDerivatives: not provided (canInterpolateInputs = false)");
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[], fmi2Real value[]) {
    Instance *in = instance(c);
    (void)vr, (void)nvr, (void)order, (void)value;
    if (!in) return fmi2Error;
    log_error(in, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder = 0)");
    return fmi2Error;
}

FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                                    size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                                    size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    Instance *in = instance(c);
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    if (!in) return fmi2Error;
    log_error(in, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative = false)");
    return fmi2Error;
}

/* ------------------------------------------------------------------------- FMU states (whole, exact) */

static StateBlock *registered(Instance *in, fmi2FMUstate state) {
    StateBlock *s;
    for (s = in->states; s; s = s->next)
        if ((void *)s == state) return s;
    return NULL;
}

static fmi2Status unknown_state(Instance *in, const char *function) {
    log_error(in, "%s: the FMU state was not handed out by this instance (or was freed)", function);
    return fmi2Error;
}

static StateBlock *new_state(Instance *in, const char *function) {
    StateBlock *s = (StateBlock *)calloc(1, sizeof *s);
    if (!s) {
        log_error(in, "%s: out of memory", function);
        return NULL;
    }
    s->magic = STATE_MAGIC;
    s->next = in->states;
    in->states = s;
    return s;
}

/* Undo new_state (its block is the newest) when filling it failed. */
static void drop_new_state(Instance *in, StateBlock *s) {
    in->states = s->next;
    s->magic = 0;
    put_memory(in, s->d.dyn);
    free(s);
}

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *in = instance(c);
    StateBlock *s;
    if (!in) return fmi2Error;
    if (!state) return null_argument(in, "fmi2GetFMUstate", "FMUstate");
    if (*state) {
        s = registered(in, *state);
        if (!s) return unknown_state(in, "fmi2GetFMUstate");
    } else {
        s = new_state(in, "fmi2GetFMUstate");
        if (!s) return fmi2Error;
    }
    if (copy_data(in, &s->d, &in->d)) {
        if (!*state) drop_new_state(in, s);
        out_of_memory(in, "fmi2GetFMUstate", in->d.n_dyn, 0);
        return fmi2Error;
    }
    *state = s;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    Instance *in = instance(c);
    StateBlock *s;
    if (!in) return fmi2Error;
    if (!state) return null_argument(in, "fmi2SetFMUstate", "FMUstate");
    s = registered(in, state);
    if (!s) return unknown_state(in, "fmi2SetFMUstate");
    if (size_text(in, fracimp_text_size(&s->d)) || copy_data(in, &in->d, &s->d)) {
        out_of_memory(in, "fmi2SetFMUstate", s->d.n_dyn, fracimp_text_size(&s->d));
        return fmi2Error;
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *in = instance(c);
    StateBlock **p;
    if (!in) return fmi2Error;
    if (!state) return null_argument(in, "fmi2FreeFMUstate", "FMUstate");
    if (!*state) return fmi2OK;
    for (p = &in->states; *p; p = &(*p)->next) {
        if ((void *)*p == *state) {
            StateBlock *s = *p;
            *p = s->next;
            s->magic = 0;
            put_memory(in, s->d.dyn);
            free(s);
            *state = NULL;
            return fmi2OK;
        }
    }
    return unknown_state(in, "fmi2FreeFMUstate");
}

static unsigned long long fnv1a(const unsigned char *p, size_t n) {
    unsigned long long h = 0xcbf29ce484222325ULL;
    size_t i;
    for (i = 0; i < n; i++) {
        h ^= p[i];
        h *= 0x100000001b3ULL;
    }
    return h;
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    Instance *in = instance(c);
    if (!in) return fmi2Error;
    if (!state) return null_argument(in, "fmi2SerializedFMUstateSize", "FMUstate");
    if (!size) return null_argument(in, "fmi2SerializedFMUstateSize", "size");
    if (!registered(in, state)) return unknown_state(in, "fmi2SerializedFMUstateSize");
    *size = SERIAL_SIZE(&registered(in, state)->d);
    return fmi2OK;
}

/* Layout (native byte order: a state is for this binary): tag, GUID (NUL padded), payload size, the
 * payload (the ModelData, its dyn pointer NULL, then its n_dyn doubles of dynamic memory), FNV-1a hash of
 * the payload. */
FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte data[], size_t size) {
    Instance *in = instance(c);
    StateBlock *s;
    unsigned long long n, hash;
    char guid[GUID_FIELD];
    unsigned char *p = (unsigned char *)data;
    ModelData flat;
    if (!in) return fmi2Error;
    if (!state) return null_argument(in, "fmi2SerializeFMUstate", "FMUstate");
    if (!data) return null_argument(in, "fmi2SerializeFMUstate", "serializedState");
    s = registered(in, state);
    if (!s) return unknown_state(in, "fmi2SerializeFMUstate");
    if (size < SERIAL_SIZE(&s->d)) {
        log_error(in, "fmi2SerializeFMUstate: size = %lu is smaller than the size reported by "
                  "fmi2SerializedFMUstateSize, %lu", (unsigned long)size, (unsigned long)SERIAL_SIZE(&s->d));
        return fmi2Error;
    }
    n = sizeof flat + s->d.n_dyn * sizeof(double);
    flat = s->d;
    flat.dyn = NULL;
    memset(guid, 0, sizeof guid);
    strncpy(guid, MODEL_GUID, sizeof guid - 1);
    memcpy(p, SERIAL_TAG, sizeof SERIAL_TAG);
    p += sizeof SERIAL_TAG;
    memcpy(p, guid, sizeof guid);
    p += sizeof guid;
    memcpy(p, &n, 8);
    p += 8;
    memcpy(p, &flat, sizeof flat);
    if (s->d.n_dyn) memcpy(p + sizeof flat, s->d.dyn, s->d.n_dyn * sizeof(double));
    hash = fnv1a(p, (size_t)n);
    p += n;
    memcpy(p, &hash, 8);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte data[], size_t size,
                                               fmi2FMUstate *state) {
    Instance *in = instance(c);
    const unsigned char *p = (const unsigned char *)data;
    char guid[GUID_FIELD];
    unsigned long long n, hash;
    size_t extra;
    ModelData d;
    StateBlock *s;
    double *own;
    if (!in) return fmi2Error;
    if (!data) return null_argument(in, "fmi2DeSerializeFMUstate", "serializedState");
    if (!state) return null_argument(in, "fmi2DeSerializeFMUstate", "FMUstate");
    memset(guid, 0, sizeof guid);
    strncpy(guid, MODEL_GUID, sizeof guid - 1);
    if (size < SERIAL_BASE || (size - SERIAL_BASE) % sizeof(double) != 0
        || memcmp(p, SERIAL_TAG, sizeof SERIAL_TAG) != 0 || memcmp(p + sizeof SERIAL_TAG, guid, sizeof guid) != 0) {
        log_error(in, "fmi2DeSerializeFMUstate: the %lu bytes are not a fracimp-fmu FMU state of this "
                  MODEL_NAME " binary (expected %lu bytes and its dynamic memory, with its tag and GUID)",
                  (unsigned long)size, (unsigned long)SERIAL_BASE);
        return fmi2Error;
    }
    extra = size - SERIAL_BASE;
    p += sizeof SERIAL_TAG + sizeof guid;
    memcpy(&n, p, 8);
    memcpy(&d, p + 8, sizeof d);
    memcpy(&hash, p + 8 + sizeof d + extra, 8);
    if (n != sizeof d + extra || d.n_dyn != extra / sizeof(double) || d.dyn != NULL
        || hash != fnv1a(p + 8, (size_t)n) || d.phase < P_INSTANTIATED || d.phase > P_TERMINATED
        || (d.kept != 0 && d.kept != 1) || memchr(d.error, 0, sizeof d.error) == NULL
        || (d.n_dyn != 0 && d.n_dyn != fracimp_dynamic_size(&d))
        || (d.prepared && d.n_dyn != fracimp_dynamic_size(&d))) {
        log_error(in, "fmi2DeSerializeFMUstate: not a fracimp-fmu FMU state (damaged: size, hash or "
                  "contents do not check)");
        return fmi2Error;
    }
    if (*state) {
        s = registered(in, *state);
        if (!s) return unknown_state(in, "fmi2DeSerializeFMUstate");
    } else {
        s = new_state(in, "fmi2DeSerializeFMUstate");
        if (!s) return fmi2Error;
    }
    if (size_dynamic(in, &s->d, d.n_dyn)) {
        if (!*state) drop_new_state(in, s);
        out_of_memory(in, "fmi2DeSerializeFMUstate", d.n_dyn, 0);
        return fmi2Error;
    }
    own = s->d.dyn;
    s->d = d;
    s->d.dyn = own;
    if (d.n_dyn) memcpy(own, p + 8 + sizeof d, extra);
    *state = s;
    return fmi2OK;
}
