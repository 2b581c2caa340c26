/* A plain C FMI 3.0 host for tests/test_pythonfmu3.py: it dlopens the FMI 3.0 pythonfmu FMUs as any C
 * importer does, with no Python of its own (run with an empty environment).
 *
 * usage: loop3 threads DIR ID TOKEN N
 *   two instances of one FMU (input vr 0, output vr 2), instantiated and stepped N times (h = 0.1 ms, the
 *   input sin(n / 100)) each from its own thread, then freed from the main thread and the FMU dlclosed:
 *   prints "THREADS out1 out2" (%.17g, the last outputs: equal), then "DONE".
 *        loop3 CTRL_DIR CTRL_TOKEN PLANT_DIR PLANT_TOKEN N EVERY F_H
 *   CTRL_DIR, PLANT_DIR: unpacked FractionalImpedance.fmu and MotorPlant.fmu; N plant steps of 0.1 ms, the
 *   controller every EVERY of them, the human force F_H held: the loop of fracimp_fmu.control.simulate_loop
 *   (times as integer nanoseconds / 1e9). Prints "ROW x v F_m" per plant step (%.17g), then the statuses of
 *   a short set of bad calls on the controller, "BAD name status logged", whether SIGINT still has its default
 *   disposition ("SIG 1": the FMUs' Python took no signal handler), then "DONE".
 */
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

typedef struct {
    void *lib;
    fmi3Instance c;
    fmi3GetFloat64TYPE *get;
    fmi3SetFloat64TYPE *set;
    fmi3DoStepTYPE *step;
} Fmu;

static int n_logged;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)env;
    n_logged++;
    fprintf(stderr, "LOG %d %s %s\n", status, category, message);
}

static void *sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p) { fprintf(stderr, "missing %s\n", name); exit(2); }
    return p;
}

static Fmu open_fmu(const char *dir, const char *id, const char *token) {
    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", dir, id);
    snprintf(resources, sizeof resources, "%s/resources/", dir);
    Fmu f = {0};
    f.lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f.lib) { fprintf(stderr, "dlopen %s: %s\n", path, dlerror()); exit(2); }
    fmi3InstantiateCoSimulationTYPE *inst = sym(f.lib, "fmi3InstantiateCoSimulation");
    f.get = sym(f.lib, "fmi3GetFloat64");
    f.set = sym(f.lib, "fmi3SetFloat64");
    f.step = sym(f.lib, "fmi3DoStep");
    f.c = inst(id, token, resources, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, NULL, logger, NULL);
    if (!f.c) { fprintf(stderr, "instantiate %s failed\n", id); exit(2); }
    fmi3EnterInitializationModeTYPE *enter = sym(f.lib, "fmi3EnterInitializationMode");
    fmi3ExitInitializationModeTYPE *exit_init = sym(f.lib, "fmi3ExitInitializationMode");
    if (enter(f.c, fmi3False, 0.0, 0.0, fmi3False, 0.0) != fmi3OK || exit_init(f.c) != fmi3OK) {
        fprintf(stderr, "initialisation of %s failed\n", id);
        exit(2);
    }
    return f;
}

static double get1(Fmu *f, fmi3ValueReference vr) {
    double v = NAN;
    if (f->get(f->c, &vr, 1, &v, 1) != fmi3OK) { fprintf(stderr, "get %u failed\n", vr); exit(2); }
    return v;
}

static void set1(Fmu *f, fmi3ValueReference vr, double v) {
    if (f->set(f->c, &vr, 1, &v, 1) != fmi3OK) { fprintf(stderr, "set %u failed\n", vr); exit(2); }
}

static void step(Fmu *f, double t, double h) {
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
    if (f->step(f->c, t, h, fmi3False, &event, &terminate, &early, &last) != fmi3OK || last != t + h || event ||
        terminate || early) {
        fprintf(stderr, "step at %g failed\n", t);
        exit(2);
    }
}

enum { CTRL_X = 0, CTRL_FM = 2, CTRL_BD = 5, PLANT_FM = 0, PLANT_FH = 1, PLANT_X = 2, PLANT_V = 3 };

typedef struct {
    Fmu f;
    long n;
    double out;
} Worker;

static void *work(void *arg) {
    Worker *w = arg;
    for (long i = 0; i < w->n; i++) {
        set1(&w->f, 0, sin((double)i / 100.0));
        step(&w->f, (double)(i * 100000) / 1e9, (double)((i + 1) * 100000) / 1e9 - (double)(i * 100000) / 1e9);
        w->out = get1(&w->f, 2);
    }
    return NULL;
}

static int threads(const char *dir, const char *id, const char *token, long n) {
    Worker w[2] = {{open_fmu(dir, id, token), n, NAN}, {open_fmu(dir, id, token), n, NAN}};
    pthread_t t[2];
    for (int k = 0; k < 2; k++) pthread_create(&t[k], NULL, work, &w[k]);
    for (int k = 0; k < 2; k++) pthread_join(t[k], NULL);
    for (int k = 0; k < 2; k++) ((fmi3FreeInstanceTYPE *)sym(w[k].f.lib, "fmi3FreeInstance"))(w[k].f.c);
    printf("THREADS %.17g %.17g\n", w[0].out, w[1].out);
    dlclose(w[0].f.lib);
    dlclose(w[1].f.lib);
    printf("DONE\n");
    return 0;
}

int main(int argc, char **argv) {
    if (argc == 6 && !strcmp(argv[1], "threads")) return threads(argv[2], argv[3], argv[4], strtol(argv[5], NULL, 10));
    if (argc != 8) { fprintf(stderr, "usage: loop3 CTRL_DIR CTRL_TOKEN PLANT_DIR PLANT_TOKEN N EVERY F_H\n"); return 2; }
    Fmu ctrl = open_fmu(argv[1], "FractionalImpedance", argv[2]);
    Fmu plant = open_fmu(argv[3], "MotorPlant", argv[4]);
    long n = strtol(argv[5], NULL, 10), every = strtol(argv[6], NULL, 10);
    double f_h = strtod(argv[7], NULL);
    const long ns = 100000; /* 0.1 ms */
    double published = get1(&ctrl, CTRL_FM), pending = published;
    for (long i = 0; i < n; i++) {
        double t = (double)(i * ns) / 1e9, t1 = (double)((i + 1) * ns) / 1e9;
        if (i % every == 0) published = pending;
        double x = get1(&plant, PLANT_X), v = get1(&plant, PLANT_V);
        printf("ROW %.17g %.17g %.17g\n", x, v, published);
        if (i % every == 0) {
            set1(&ctrl, CTRL_X, x);
            step(&ctrl, t, (double)((i + every) * ns) / 1e9 - t);
            pending = get1(&ctrl, CTRL_FM);
        }
        set1(&plant, PLANT_FM, published);
        set1(&plant, PLANT_FH, f_h);
        step(&plant, t, t1 - t);
    }
    /* bad calls on the controller, each after a reset to a stepping instance */
    fmi3ResetTYPE *reset = sym(ctrl.lib, "fmi3Reset");
    fmi3EnterInitializationModeTYPE *enter = sym(ctrl.lib, "fmi3EnterInitializationMode");
    fmi3ExitInitializationModeTYPE *exit_init = sym(ctrl.lib, "fmi3ExitInitializationMode");
    fmi3ValueReference x = CTRL_X, unknown = 999, b_d = CTRL_BD;
    double value = 0.0, nan_value = NAN, negative = -1.0, two[2];
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
    struct { const char *name; int before_init; } bad[] = {
        {"null_values", 0}, {"null_vrs", 0}, {"unknown_vr", 0}, {"n_values", 0}, {"nan_input", 0},
        {"step_after_nan", 0}, {"out_of_range_parameter", 1}, {"null_step_results", 0},
    };
    for (size_t k = 0; k < sizeof bad / sizeof *bad; k++) {
        int logged = n_logged;
        reset(ctrl.c);
        if (!bad[k].before_init) {
            enter(ctrl.c, fmi3False, 0.0, 0.0, fmi3False, 0.0);
            exit_init(ctrl.c);
        }
        logged = n_logged;
        fmi3Status s = fmi3OK;
        const char *name = bad[k].name;
        if (!strcmp(name, "null_values")) s = ctrl.get(ctrl.c, &x, 1, NULL, 1);
        else if (!strcmp(name, "null_vrs")) s = ctrl.set(ctrl.c, NULL, 1, &value, 1);
        else if (!strcmp(name, "unknown_vr")) s = ctrl.get(ctrl.c, &unknown, 1, &value, 1);
        else if (!strcmp(name, "n_values")) s = ctrl.get(ctrl.c, &x, 1, two, 2);
        else if (!strcmp(name, "nan_input")) s = ctrl.set(ctrl.c, &x, 1, &nan_value, 1);
        else if (!strcmp(name, "step_after_nan")) {
            ctrl.set(ctrl.c, &x, 1, &nan_value, 1);
            logged = n_logged;
            s = ctrl.step(ctrl.c, 0.0, 5e-4, fmi3False, &event, &terminate, &early, &last);
        } else if (!strcmp(name, "out_of_range_parameter")) s = ctrl.set(ctrl.c, &b_d, 1, &negative, 1);
        else if (!strcmp(name, "null_step_results")) s = ctrl.step(ctrl.c, 0.0, 5e-4, fmi3False, NULL, NULL, NULL, NULL);
        printf("BAD %s %d %d\n", name, s, n_logged > logged);
    }
    reset(ctrl.c);
    enter(ctrl.c, fmi3False, 0.0, 0.0, fmi3False, 0.0);
    exit_init(ctrl.c);
    printf("BAD usable_after_reset %d %d\n", ctrl.step(ctrl.c, 0.0, 5e-4, fmi3False, &event, &terminate, &early, &last),
           0);
    struct sigaction sa;
    sigaction(SIGINT, NULL, &sa);
    printf("SIG %d\n", sa.sa_handler == SIG_DFL);
    ((fmi3FreeInstanceTYPE *)sym(ctrl.lib, "fmi3FreeInstance"))(ctrl.c);
    ((fmi3FreeInstanceTYPE *)sym(plant.lib, "fmi3FreeInstance"))(plant.c);
    printf("DONE\n");
    return 0;
}
