/* atan2 over arrays, from SLEEF's deterministic functions (the cinz_ family: no FMA, and
 * the same bits whichever vector width runs): at most 1.0 ULP from the exact angle, so at
 * most ~1 ULP from glibc's atan2. AVX where the CPU has it, else SSE2 (every x86-64);
 * elsewhere SLEEF's portable C. */
#ifndef KX_ATAN2V_H
#define KX_ATAN2V_H

#include <stddef.h>

/* out[i] = atan2(y[i], x[i]) for i < n; out may not alias y or x. */
void kx_atan2v(const double *y, const double *x, double *out, size_t n);

/* Tests: the path to take instead of the CPU's choice. SCALAR is SLEEF's portable C version
 * of the same function; SSE2 is honoured on x86 only. Not while other threads call kx_atan2v. */
typedef enum { KX_ATAN2V_AUTO, KX_ATAN2V_SCALAR, KX_ATAN2V_SSE2 } kx_atan2v_mode;
void kx_atan2v_force(kx_atan2v_mode mode);
/* The path kx_atan2v takes now: "avx", "sse2" or "scalar". */
const char *kx_atan2v_path(void);

#endif
