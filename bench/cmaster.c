/* Minimal C co-simulation master for bench/cosim.py: the floor of what the FMUs themselves cost.
 *
 * Two FMI 2.0 CS FMUs, plant and controller, stepped with Jacobi transfer and zero-order hold:
 * plant every 1 tick, controller every `ratio` ticks; plant.x -> ctrl.x, ctrl.F_m -> plant.F_m, and a
 * sine human force on plant.F_h. Times as libcosim: ns / 1e9. Prints one JSON line.
 *
 * usage: cmaster PLANT_DIR PLANT_ID PLANT_GUID CTRL_DIR CTRL_ID CTRL_GUID
 *                VR_PLANT_X VR_PLANT_FM VR_PLANT_FH VR_CTRL_X VR_CTRL_FM
 *                PLANT_STEP_NS RATIO STOP_NS
 */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "fmi2Functions.h"

typedef struct {
    void *lib;
    fmi2Component c;
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_;
    fmi2DoStepTYPE *step;
    fmi2GetRealTYPE *get;
    fmi2SetRealTYPE *set;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_;
} Fmu;

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c, fmi2String m, ...) {
    (void)e; (void)c;
    fprintf(stderr, "[%d] %s: %s\n", s, n, m); /* message printed as data, never as a format */
}

static void *sym(void *lib, const char *name) {
    void *p = dlsym(lib, name);
    if (!p) { fprintf(stderr, "missing %s: %s\n", name, dlerror()); exit(2); }
    return p;
}

static void load(Fmu *f, const char *dir, const char *id, const char *guid, const char *name,
                 fmi2CallbackFunctions *cb) {
    char path[4096], uri[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) { fprintf(stderr, "dlopen %s: %s\n", path, dlerror()); exit(2); }
    f->instantiate = sym(f->lib, "fmi2Instantiate");
    f->setup = sym(f->lib, "fmi2SetupExperiment");
    f->enter = sym(f->lib, "fmi2EnterInitializationMode");
    f->exit_ = sym(f->lib, "fmi2ExitInitializationMode");
    f->step = sym(f->lib, "fmi2DoStep");
    f->get = sym(f->lib, "fmi2GetReal");
    f->set = sym(f->lib, "fmi2SetReal");
    f->terminate = sym(f->lib, "fmi2Terminate");
    f->free_ = sym(f->lib, "fmi2FreeInstance");
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    f->c = f->instantiate(name, fmi2CoSimulation, guid, uri, cb, fmi2False, fmi2False);
    if (!f->c) { fprintf(stderr, "instantiate %s failed\n", name); exit(2); }
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

#define CHECK(x) do { if ((x) > fmi2Warning) { fprintf(stderr, "%s failed at line %d\n", #x, __LINE__); return 3; } } while (0)

int main(int argc, char **argv) {
    if (argc != 15) { fprintf(stderr, "usage: see source\n"); return 2; }
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    Fmu plant, ctrl;
    load(&plant, argv[1], argv[2], argv[3], "plant", &cb);
    load(&ctrl, argv[4], argv[5], argv[6], "ctrl", &cb);
    fmi2ValueReference vr_px = atoi(argv[7]), vr_pfm = atoi(argv[8]), vr_pfh = atoi(argv[9]);
    fmi2ValueReference vr_cx = atoi(argv[10]), vr_cfm = atoi(argv[11]);
    long long step_ns = atoll(argv[12]), ratio = atoll(argv[13]), stop_ns = atoll(argv[14]);
    CHECK(plant.setup(plant.c, fmi2False, 0, 0, fmi2True, stop_ns / 1e9));
    CHECK(ctrl.setup(ctrl.c, fmi2False, 0, 0, fmi2True, stop_ns / 1e9));
    CHECK(plant.enter(plant.c)); CHECK(ctrl.enter(ctrl.c));
    CHECK(plant.exit_(plant.c)); CHECK(ctrl.exit_(ctrl.c));
    double x = 0, fm = 0, fh, checksum = 0;
    long long n = stop_ns / step_ns;
    double t0 = now();
    for (long long k = 0; k < n; k++) {
        long long tick = k * step_ns;
        double t = tick / 1e9;
        fh = sin(2 * M_PI * 5.0 * t);
        if (k % ratio == 0) {  /* Jacobi: both read before either steps */
            CHECK(ctrl.set(ctrl.c, &vr_cx, 1, &x));
        }
        CHECK(plant.set(plant.c, &vr_pfm, 1, &fm));
        CHECK(plant.set(plant.c, &vr_pfh, 1, &fh));
        if (k % ratio == 0) {
            CHECK(ctrl.step(ctrl.c, t, (tick + ratio * step_ns) / 1e9 - t, fmi2True));
            CHECK(ctrl.get(ctrl.c, &vr_cfm, 1, &fm));
        }
        CHECK(plant.step(plant.c, t, (tick + step_ns) / 1e9 - t, fmi2True));
        CHECK(plant.get(plant.c, &vr_px, 1, &x));
        checksum += x;
    }
    double wall = now() - t0;
    printf("{\"wall_s\": %.9g, \"plant_steps\": %lld, \"x_final\": %.17g, \"checksum\": %.17g}\n", wall, n, x, checksum);
    fflush(stdout);
    plant.terminate(plant.c); ctrl.terminate(ctrl.c);
    plant.free_(plant.c); ctrl.free_(ctrl.c);
    return 0;
}
