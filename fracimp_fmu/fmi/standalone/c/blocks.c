/* Numerical building blocks: see blocks.h. */
#include "fracimp_fp.h" /* first: no fused multiply-adds */

#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "blocks.h"
#include "maths.h"

#define FRACIMP_PI 0x1.921fb54442d18p+1        /* math.pi */
#define DERIVATIVE_ZETA 0x1.6a09e667f3bccp-1   /* impedance.DERIVATIVE_ZETA = 1/sqrt(2) */

void fracimp_derivative_filter(double f_d, double T, double *out) {
    /* c = 2/T; w = c tan(pi f_d T); a = [c c + 2 zeta w c + w w, 2 (w w - c c), c c - 2 zeta w c + w w];
     * num = w w [[1, 2, 1], [c, 0, -c], [c c, -2 c c, c c]] / a[0]; den = a / a[0] */
    const double c = 2.0 / T;
    const double w = c * fracimp_tan(FRACIMP_PI * f_d * T);
    const double a0 = c * c + 2 * DERIVATIVE_ZETA * w * c + w * w;
    const double a1 = 2 * (w * w - c * c);
    const double a2 = c * c - 2 * DERIVATIVE_ZETA * w * c + w * w;
    const double ww = w * w;
    out[0] = a1 / a0;
    out[1] = a2 / a0;
    out[2] = ww * c / a0;
    out[3] = ww * 0.0 / a0;
    out[4] = ww * -c / a0;
    out[5] = ww * (c * c) / a0;
    out[6] = ww * (-2 * c * c) / a0;
    out[7] = ww * (c * c) / a0;
    out[8] = 1.0 + (out[0] + out[1]);
}

#define ZMAX (2 * (FRACIMP_MAX_LAGS + 2))

/* dob._expm: scaling and squaring of a Taylor series, on an n x n row-major matrix (in place). */
static void expm(double *M, int n) {
    double X[ZMAX * ZMAX] = {0.0}, E[ZMAX * ZMAX] = {0.0}, term[ZMAX * ZMAX] = {0.0}, tmp[ZMAX * ZMAX] = {0.0};
    double norm = 0.0;
    int i, j, l, k, s = 0;
    for (i = 0; i < n; i++) {
        double row = 0.0;
        for (j = 0; j < n; j++) row += fabs(M[i * n + j]);
        if (row > norm) norm = row;
    }
    if (norm > 0.25) { /* the least s with norm / 2^s <= 1/4, exactly */
        int exponent;
        const double mantissa = frexp(norm / 0.25, &exponent);
        s = exponent - (mantissa == 0.5);
    }
    for (i = 0; i < n * n; i++) X[i] = M[i] / ldexp(1.0, s);
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) E[i * n + j] = term[i * n + j] = i == j ? 1.0 : 0.0;
    for (k = 1; k < 18; k++) { /* ||X|| <= 1/4: the remainder is below 1e-25 */
        for (i = 0; i < n; i++)
            for (j = 0; j < n; j++) {
                double acc = 0.0;
                for (l = 0; l < n; l++) acc += term[i * n + l] * X[l * n + j];
                tmp[i * n + j] = acc / k;
            }
        for (i = 0; i < n * n; i++) {
            term[i] = tmp[i];
            E[i] = E[i] + term[i];
        }
    }
    for (k = 0; k < s; k++) {
        for (i = 0; i < n; i++)
            for (j = 0; j < n; j++) {
                double acc = 0.0;
                for (l = 0; l < n; l++) acc += E[i * n + l] * E[l * n + j];
                tmp[i * n + j] = acc;
            }
        for (i = 0; i < n * n; i++) E[i] = tmp[i];
    }
    for (i = 0; i < n * n; i++) M[i] = E[i];
}

/* dob._zoh with average=True: E = expm([[Z h, I h], [0, 0]]), Z = [[Ac, Bc], [0, 0]] (n states, p inputs);
 * Phi = E[:n, :n], Gam = E[:n, n:n+p], mean = E[:n, n+p:] / h = [Ia, Ib]. */
static void zoh(const double *Ac, const double *Bc, int n, int p, double h, double *Phi, double *Gam,
                double *Ia, double *Ib) {
    double big[ZMAX * ZMAX] = {0.0};
    const int q = n + p, N = 2 * q;
    int i, j;
    for (i = 0; i < N * N; i++) big[i] = 0.0;
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) big[i * N + j] = Ac[i * n + j] * h;
        for (j = 0; j < p; j++) big[i * N + n + j] = Bc[i * p + j] * h;
    }
    for (i = 0; i < q; i++) big[i * N + q + i] = 1.0 * h;
    expm(big, N);
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) Phi[i * n + j] = big[i * N + j];
        for (j = 0; j < p; j++) Gam[i * p + j] = big[i * N + n + j];
        if (Ia)
            for (j = 0; j < n; j++) Ia[i * n + j] = big[i * N + q + j] / h;
        if (Ib)
            for (j = 0; j < p; j++) Ib[i * p + j] = big[i * N + q + n + j] / h;
    }
}

void fracimp_dob_coefficients(double M_n, double B_n, double tau, int n, double M_m, double B_m, double K_m,
                              double r_m, double h, double *out) {
    double Ac[FRACIMP_MAX_LAGS * FRACIMP_MAX_LAGS] = {0.0}, Bc[FRACIMP_MAX_LAGS * 2] = {0.0};
    double Phi[FRACIMP_MAX_LAGS * FRACIMP_MAX_LAGS] = {0.0}, Gam[FRACIMP_MAX_LAGS * 2] = {0.0};
    double Ia[FRACIMP_MAX_LAGS * FRACIMP_MAX_LAGS] = {0.0}, Ib[FRACIMP_MAX_LAGS * 2] = {0.0};
    double Am[4] = {0.0}, Bm[2] = {0.0}, Pm[4] = {0.0}, Gm[2] = {0.0};
    const int spring = K_m > 0 && r_m == 1.0, m = spring ? 2 : 1;
    const double damping = B_m + (r_m == 0.0 ? K_m : 0.0);
    double *o = out;
    int i, j;
    /* Q_int (P_n^-1 v - F_m): states w = e_1 - (M_n/tau) v and the lags e_2..e_n, inputs [v, F_m] */
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) Ac[i * n + j] = ((i == j + 1 ? 1.0 : 0.0) - (i == j ? 1.0 : 0.0)) / tau;
    for (i = 0; i < 2 * n; i++) Bc[i] = 0.0;
    Bc[0] = (B_n - M_n / tau) / tau;
    Bc[1] = -1.0 / tau;
    if (n >= 2) Bc[2] = M_n / (tau * tau);
    zoh(Ac, Bc, n, 2, h, Phi, Gam, Ia, Ib);
    for (j = 0; j < n; j++) *o++ = Ia[(n - 1) * n + j];    /* c @ Ia, c = e_n */
    *o++ = Ib[(n - 1) * 2 + 0] + (n == 1 ? M_n / tau : 0.0); /* d = c @ Ib + [M_n/tau (one lag), 0] */
    *o++ = Ib[(n - 1) * 2 + 1] + 0.0;
    for (i = 0; i < n * n; i++) *o++ = Phi[i];
    for (i = 0; i < 2 * n; i++) *o++ = Gam[i];
    /* P_M: states [v_ref (, model position)] */
    if (spring) {
        Am[0] = -damping / M_m;
        Am[1] = -K_m / M_m;
        Am[2] = 1.0;
        Am[3] = 0.0;
        Bm[0] = 1.0 / M_m;
        Bm[1] = 0.0;
    } else {
        Am[0] = -damping / M_m;
        Bm[0] = 1.0 / M_m;
    }
    zoh(Am, Bm, m, 1, h, Pm, Gm, NULL, NULL);
    for (i = 0; i < m * m; i++) *o++ = Pm[i];
    for (i = 0; i < m; i++) *o++ = Gm[i];
}

void fracimp_gl_integrator(double r, double T, int L, double *out) {
    const double s = -r; /* gl_weights(s, L) for s^s, s = -r */
    int j;
    out[0] = 1.0;
    for (j = 1; j <= L; j++) out[j] = out[j - 1] * (1.0 - (s + 1.0) / j);
    out[L + 1] = pow(T, -s);
}

int64_t fracimp_gl_memory(double f_low, double T, int64_t max) {
    const double L = ceil(1.0 / (f_low * T));
    return L < (double)max ? (int64_t)L : max;
}

void fracimp_velocity_weights(double m, double *out) {
    int p;
    for (p = 0; p < m; p++) out[p] = (2.0 * p + 1.0 - m) / (2.0 * m);
}

void fracimp_repr(double x, char *out) {
    int digits;
    if (x == floor(x) && fabs(x) < 1e16) {
        sprintf(out, "%.1f", x);
        return;
    }
    for (digits = 1; digits < 17; digits++) {
        sprintf(out, "%.*g", digits, x);
        if (strtod(out, NULL) == x) return;
    }
    sprintf(out, "%.17g", x);
}

size_t fracimp_append(char *buf, size_t size, size_t used, const char *text) {
    const size_t n = strlen(text);
    if (used + n < size) {
        memcpy(buf + used, text, n + 1);
        return used + n;
    }
    return used;
}
