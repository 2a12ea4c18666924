/* The root smoother's ADMM projection (smooth_root.c), the scalar code and its AVX copy
 * (smooth_root_avx.c): for each of n points, x, z side by side in t (targets), u and x, z is
 * x + u projected into the KX_SMOOTH_MARGIN disc around t, u takes its over-relaxed step and
 * x becomes the next solve's right-hand side. inside: a squared distance at or below it is
 * inside the disc (no sqrt, no division). Both give the same bits. */
#ifndef KX_MOTION_SMOOTH_ROOT_AVX_H
#define KX_MOTION_SMOOTH_ROOT_AVX_H

#define KX_SMOOTH_MARGIN 0.06
#define KX_SMOOTH_OVERRELAX 1.8

void kx_smooth_project_scalar(int n, const double *t, double *u, double *x, double rho,
                              double inside);
#if defined(__x86_64__) || defined(__i386__)
/* The points in pairs; returns how many it did (n rounded down to even): the caller does
 * the last one with the scalar code. */
int kx_smooth_project_avx(int n, const double *t, double *u, double *x, double rho, double inside);
#endif

#endif
