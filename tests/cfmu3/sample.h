/* The model of the FMI 3.0 and FMI 2.0 test FMUs (csample.c, csample2.c): a sampled two-rate filter.
 *
 * Input partition (every T_IN): x_held = u, g_held = g. Output partition (every DT = T_IN / RATIO): if on,
 * z = a z + (1 - a) x_held; y = z + w; n += 1; the arrays (an FMU built with them, csample.c -DWITH_ARRAY):
 * gy[0] = a gy[0] + (1 - a) (g_held[0] + g_held[1]), gy[1] = a gy[1] + (1 - a) g_held[2]. sample_ticks runs
 * both on the grid t0 + k DT (the input partition first at a shared instant), the tick rule of the
 * project's FMUs.
 */

#ifndef SAMPLE_H
#define SAMPLE_H

#include <math.h>

#define T_IN 1e-3
#define RATIO 2
#define DT (T_IN / RATIO)
#define TICK_TOL 1e-3
#define N_G 3
#define N_GY 2

typedef struct {
    double t0, time;
    long long k_next;
    double a, u, w, x_held, z, y;
    double g[N_G], g_held[N_G], gy[N_GY];
    int n, on;
} Sample;

static void sample_reset(Sample *m) {
    m->t0 = m->time = 0.0;
    m->k_next = 0;
    m->a = 0.5;
    m->u = m->w = m->x_held = m->z = m->y = 0.0;
    m->g[0] = m->g_held[0] = 1.0, m->g[1] = m->g_held[1] = 2.0, m->g[2] = m->g_held[2] = 3.0; /* g's start */
    m->gy[0] = m->gy[1] = 0.0;
    m->n = 0;
    m->on = 1;
}

static void input_partition(Sample *m) {
    int i;
    m->x_held = m->u;
    for (i = 0; i < N_G; i++) m->g_held[i] = m->g[i];
}

static void output_partition(Sample *m) {
    if (m->on) {
        m->z = m->a * m->z + (1.0 - m->a) * m->x_held;
        m->gy[0] = m->a * m->gy[0] + (1.0 - m->a) * (m->g_held[0] + m->g_held[1]);
        m->gy[1] = m->a * m->gy[1] + (1.0 - m->a) * m->g_held[2];
    }
    m->y = m->z + m->w;
    m->n += 1;
}

/* The ticks of a step from t to t + h: k_next .. k_end - 1, k_end = max(k_next, ceil((t + h - t0)/DT - TICK_TOL)). */
static void sample_ticks(Sample *m, double t, double h) {
    long long k, k_end = (long long)ceil((t + h - m->t0) / DT - TICK_TOL);
    if (k_end < m->k_next) k_end = m->k_next;
    for (k = m->k_next; k < k_end; k++) {
        if (k % RATIO == 0) input_partition(m);
        output_partition(m);
    }
    m->k_next = k_end;
}

#endif
