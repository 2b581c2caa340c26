/* Native stepping loop of the master (fracimp_fmu/cosim/native.py builds and loads it).
 *
 * It does exactly what _Plan.run does in Python, without the per-call cost of ctypes: Jacobi or
 * Gauss-Seidel transfer on an integer clock, inputs from connections and pre-evaluated signals,
 * outputs recorded after each step of an instance or on a grid. It is called with the GIL held
 * (ctypes.PyDLL), so Python FMUs re-enter the interpreter without a thread-state switch.
 */
#include <stddef.h>
#include <string.h>

typedef int (*do_step_t)(void *, double, double, int);
typedef int (*real_rw_t)(void *, const unsigned *, size_t, double *);

typedef struct {
    do_step_t do_step;
    real_rw_t set_real;
    real_rw_t get_real;
    void *component;
    long long every;      /* step in clock periods of the plan */
    long long step_ticks; /* step in clock ticks */
    int n_in;
    const unsigned *in_vr;
    double *in_buf;
    int n_links;
    const int *link_pos, *link_src, *link_idx;
    int n_sig;
    const int *sig_pos;
    const double *sig_values; /* row per own step, n_sig columns */
    int n_out;
    const unsigned *out_vr;
    double *new_buf;      /* outputs after the last step */
    double *out_buf;      /* what targets read: new_buf published at the step's end time */
    double *rec;          /* recorded rows, n_out columns */
    long long step_index; /* steps taken so far */
} Slave;

typedef struct {
    int n;
    Slave *slaves;
    const int *order;
    int gauss_seidel;
    long long start, macro;
    double ticks_per_second; /* > 0: time = ticks / tps (libcosim); else ticks * resolution */
    double resolution;
    long long record_every;  /* 0: a row after each own step; else every record_every periods */
    int failed_slave, failed_call, failed_status;
    double failed_time;
} Plan;

enum { CALL_SET_REAL = 0, CALL_DO_STEP = 1, CALL_GET_REAL = 2 };

static double seconds(const Plan *p, long long ticks) {
    return p->ticks_per_second > 0 ? (double)ticks / p->ticks_per_second : (double)ticks * p->resolution;
}

static void gather(Plan *p, Slave *s) {
    for (int i = 0; i < s->n_links; i++)
        s->in_buf[s->link_pos[i]] = p->slaves[s->link_src[i]].out_buf[s->link_idx[i]];
    const double *row = s->sig_values + s->step_index * s->n_sig;
    for (int i = 0; i < s->n_sig; i++) s->in_buf[s->sig_pos[i]] = row[i];
}

static int fail(Plan *p, int slave, int call, int status, double t) {
    p->failed_slave = slave;
    p->failed_call = call;
    p->failed_status = status;
    p->failed_time = t;
    return 1;
}

#define CALL(expr, which) do { int st_ = (expr); if (st_ > 1) return fail(p, k, which, st_, t); } while (0)

static int push(Plan *p, int k, double t) {
    Slave *s = &p->slaves[k];
    if (s->n_in) CALL(s->set_real(s->component, s->in_vr, (size_t)s->n_in, s->in_buf), CALL_SET_REAL);
    return 0;
}

static int step(Plan *p, int k, long long tick, double t) {
    Slave *s = &p->slaves[k];
    double h = seconds(p, tick + s->step_ticks) - t;
    CALL(s->do_step(s->component, t, h, 1), CALL_DO_STEP);
    return 0;
}

static int pull(Plan *p, int k, double t) {
    Slave *s = &p->slaves[k];
    if (s->n_out) CALL(s->get_real(s->component, s->out_vr, (size_t)s->n_out, s->new_buf), CALL_GET_REAL);
    return 0;
}

static void publish(Slave *s) { memcpy(s->out_buf, s->new_buf, sizeof(double) * s->n_out); }

/* Run clock periods m0 .. m1-1. Returns 0, or 1 with the failure in p->failed_*. */
int fracimp_run(Plan *p, long long m0, long long m1) {
    int due[4096];
    if (p->n > 4096) return fail(p, -1, -1, -1, 0.0);
    for (long long m = m0; m < m1; m++) {
        long long tick = p->start + m * p->macro;
        double t = seconds(p, tick);
        int nd = 0;
        for (int i = 0; i < p->n; i++)
            if (m % p->slaves[p->order[i]].every == 0) due[nd++] = p->order[i];
        if (p->gauss_seidel) {
            for (int i = 0; i < nd; i++) {
                gather(p, &p->slaves[due[i]]);
                if (push(p, due[i], t) || step(p, due[i], tick, t) || pull(p, due[i], t)) return 1;
                publish(&p->slaves[due[i]]);
            }
        } else {
            for (int i = 0; i < nd; i++) gather(p, &p->slaves[due[i]]);
            for (int i = 0; i < nd; i++) if (push(p, due[i], t)) return 1;
            for (int i = 0; i < nd; i++) if (step(p, due[i], tick, t)) return 1;
            for (int i = 0; i < nd; i++) if (pull(p, due[i], t)) return 1;
        }
        for (int i = 0; i < nd; i++) p->slaves[due[i]].step_index++;
        for (int k = 0; k < p->n; k++)  /* steps ending now are completed: publish their outputs */
            if ((m + 1) % p->slaves[k].every == 0) publish(&p->slaves[k]);
        for (int i = 0; i < nd; i++) {
            Slave *s = &p->slaves[due[i]];
            if (p->record_every == 0)
                memcpy(s->rec + s->step_index * s->n_out, s->new_buf, sizeof(double) * s->n_out);
        }
        if (p->record_every && (m + 1) % p->record_every == 0) {
            long long r = (m + 1) / p->record_every;
            for (int k = 0; k < p->n; k++) {
                Slave *s = &p->slaves[k];
                memcpy(s->rec + r * s->n_out, s->out_buf, sizeof(double) * s->n_out);
            }
        }
    }
    return 0;
}
