/* atan2 over arrays, from SLEEF's deterministic functions (the cinz_ family: no FMA, and
 * the same bits whichever vector width runs): at most 1.0 ULP from the exact angle, so at
 * most ~1 ULP from glibc's atan2. AVX where the CPU has it, else SSE2 (every x86-64);
 * elsewhere, or with KX_SIMD_SCALAR forced (simd.h), SLEEF's portable C. */
#ifndef KX_ATAN2V_H
#define KX_ATAN2V_H

#include <stddef.h>

/* out[i] = atan2(y[i], x[i]) for i < n; out may not alias y or x. */
void kx_atan2v(const double *y, const double *x, double *out, size_t n);

/* out[i] = (float)kx_atan2v's angle, the same float32 on every path; with AVX about twice
 * as fast (atan2v_avx.h), with AVX-512 eight a call (atan2v_avx512.h). */
void kx_atan2v_f32(const double *y, const double *x, float *out, size_t n);

#endif
