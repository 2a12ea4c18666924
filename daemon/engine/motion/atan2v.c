/* kx_atan2v's SSE2 and scalar paths; the AVX loop is in atan2v_avx.c, built with -mavx
 * (sleef.h declares the 256-bit functions only under __AVX__), kx_atan2v_f32's AVX-512 one
 * in atan2v_avx512.c. */
#include "motion/atan2v.h"

#include <sleef.h>

#include "motion/simd.h"

#if defined(__x86_64__) || defined(__i386__)
#include <emmintrin.h>
#define KX_ATAN2V_X86 1
void kx_atan2v_avx(const double *y, const double *x, double *out, size_t n);
void kx_atan2v_f32_avx(const double *y, const double *x, float *out, size_t n);
void kx_atan2v_f32_avx512(const double *y, const double *x, float *out, size_t n);
#endif

void kx_atan2v(const double *y, const double *x, double *out, size_t n) {
  size_t i = 0;
#ifdef KX_ATAN2V_X86
  if (kx_simd_avx()) {
    kx_atan2v_avx(y, x, out, n & ~(size_t)3);
    i = n & ~(size_t)3;
  } else if (kx_simd_forced() != KX_SIMD_SCALAR) {
    for (; i + 2 <= n; i += 2)
      _mm_storeu_pd(out + i, Sleef_cinz_atan2d2_u10sse2(_mm_loadu_pd(y + i), _mm_loadu_pd(x + i)));
  }
#endif
  for (; i < n; i++) out[i] = Sleef_cinz_atan2d1_u10purec(y[i], x[i]);
}

void kx_atan2v_f32(const double *y, const double *x, float *out, size_t n) {
  size_t i = 0;
#ifdef KX_ATAN2V_X86
  if (kx_simd_avx512()) {
    kx_atan2v_f32_avx512(y, x, out, n & ~(size_t)7);
    i = n & ~(size_t)7;
  }
  if (kx_simd_avx()) {
    kx_atan2v_f32_avx(y + i, x + i, out + i, (n - i) & ~(size_t)3);
    i += (n - i) & ~(size_t)3;
  }
#endif
  for (; i < n; i++) {
    double a;
    kx_atan2v(y + i, x + i, &a, 1);
    out[i] = (float)a;
  }
}
