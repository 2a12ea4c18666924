/* kx_sincosv_deg's AVX loop, four angles a call; built with -mavx and called only where the
 * CPU has AVX (sincosv.c). n is a multiple of 4. */
#include <stddef.h>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#include <math.h>
#include <sleef.h>

void kx_sincosv_deg_avx(const double *deg, double *sn, double *cs, size_t n);

void kx_sincosv_deg_avx(const double *deg, double *sn, double *cs, size_t n) {
  for (size_t i = 0; i < n; i += 4) {
    const __m256d r = _mm256_mul_pd(_mm256_loadu_pd(deg + i), _mm256_set1_pd(M_PI / 180.0));
    const Sleef___m256d_2 t = Sleef_cinz_sincosd4_u10avx(r);
    _mm256_storeu_pd(sn + i, t.x), _mm256_storeu_pd(cs + i, t.y);
  }
}
#endif
