/* kx_atan2v_f32's AVX-512 loop, eight angles a call (atan2v_avx512.h); built with the
 * AVX-512 flags and called only where the CPU has them (atan2v.c). n is a multiple of 8. */
#include <stddef.h>

#if defined(__x86_64__) || defined(__i386__)
#include "motion/atan2v_avx512.h"

void kx_atan2v_f32_avx512(const double *y, const double *x, float *out, size_t n);

void kx_atan2v_f32_avx512(const double *y, const double *x, float *out, size_t n) {
  for (size_t i = 0; i < n; i += 8)
    _mm256_storeu_ps(out + i, kx_atan2f8_avx512(_mm512_loadu_pd(y + i), _mm512_loadu_pd(x + i)));
}
#endif
