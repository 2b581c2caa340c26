/* Numerical building blocks of the standalone FMUs, computed when their parameters are fixed
 * (fmi2ExitInitializationMode), never per tick. Each follows its Python original operation by operation,
 * so that it gives the same bits (a test compares them). */
#ifndef FRACIMP_BLOCKS_H
#define FRACIMP_BLOCKS_H

#include <stddef.h>
#include <stdint.h>

/* control.impedance.derivative_filter(f_d, T) and its _Biquad: out = {a1, a2, v0, v1, v2, c0, c1, c2, dc}
 * (den[1], den[2], the rows s H and s^2 H of num, and the DC value 1 + (a1 + a2)). */
void fracimp_derivative_filter(double f_d, double T, double *out);

/* control.dob: DobPowerAssist._build_q and _build_model for n = floor(q) lags, P_M with a spring when
 * K_m > 0 and r_m = 1 (else K_m adds to the damping when r_m = 0), ZOH at the fast tick h (_zoh, _expm):
 * out = {q_c[n], q_dv, q_dF, q_phi[n][n], q_gam[n][2], pm_phi[m][m], pm_g[m]} with m = 2 with a spring,
 * else 1. n <= FRACIMP_MAX_LAGS. Matrix products as plain loops: the same operations as numpy's
 * up to the order BLAS adds in (a few ulps). */
#define FRACIMP_MAX_LAGS 10
void fracimp_dob_coefficients(double M_n, double B_n, double tau, int n, double M_m, double B_m, double K_m,
                              double r_m, double h, double *out);

/* fractional.gl.grunwald_letnikov(integrator(r), L, T) as the impedance core uses it: out = {w_0 .. w_L,
 * scale} with w_j = w_(j-1) (1 - (1 - r)/j) (gl_weights(-r, L), a running product as numpy's cumprod),
 * scale = T^r. */
void fracimp_gl_integrator(double r, double T, int L, double *out);
/* The Grunwald-Letnikov memory of FractionalImpedance: min(max, ceil(1/(f_low T))) samples. */
int64_t fracimp_gl_memory(double f_low, double T, int64_t max);

/* control.dob.velocity_weights(m): out[p] = (2 p + 1 - m) / (2 m), p = 0 .. m - 1 (m an integer). */
void fracimp_velocity_weights(double m, double *out);

/* Python's repr of a finite float (the shortest digits that read back as x; "1.0" for an integral x below
 * 1e16): out needs 32 bytes. */
void fracimp_repr(double x, char *out);
/* text appended to the string buf[0 .. used) (room: size bytes, a NUL after it); the new length (the same
 * if text does not fit). */
size_t fracimp_append(char *buf, size_t size, size_t used, const char *text);

#endif
