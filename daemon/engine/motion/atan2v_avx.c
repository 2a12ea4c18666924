/* kx_atan2v's and kx_atan2v_f32's AVX loops, four angles a call; built with -mavx and called only where the CPU
 * has AVX (atan2v.c). n is a multiple of 4. */
#include <stddef.h>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#include <sleef.h>

#include "motion/atan2v_avx.h"

void kx_atan2v_avx(const double *y, const double *x, double *out, size_t n);
void kx_atan2v_f32_avx(const double *y, const double *x, float *out, size_t n);

void kx_atan2v_f32_avx(const double *y, const double *x, float *out, size_t n) {
  for (size_t i = 0; i < n; i += 4)
    _mm_storeu_ps(out + i, kx_atan2f4_avx(_mm256_loadu_pd(y + i), _mm256_loadu_pd(x + i)));
}

void kx_atan2v_avx(const double *y, const double *x, double *out, size_t n) {
  for (size_t i = 0; i < n; i += 4)
    _mm256_storeu_pd(out + i,
                     Sleef_cinz_atan2d4_u10avx(_mm256_loadu_pd(y + i), _mm256_loadu_pd(x + i)));
}
#endif
