/* kx_sincosv_deg's SSE2 and scalar paths; the AVX loop is in sincosv_avx.c, built with -mavx
 * (sleef.h declares the 256-bit functions only under __AVX__). */
#include "motion/sincosv.h"

#include <math.h>
#include <sleef.h>

#include "motion/simd.h"

#if defined(__x86_64__) || defined(__i386__)
#include <emmintrin.h>
#define KX_SINCOSV_X86 1
void kx_sincosv_deg_avx(const double *deg, double *sn, double *cs, size_t n);
#endif

void kx_sincosv_deg(const double *deg, double *sn, double *cs, size_t n) {
  size_t i = 0;
#ifdef KX_SINCOSV_X86
  if (kx_simd_avx()) {
    kx_sincosv_deg_avx(deg, sn, cs, n & ~(size_t)3);
    i = n & ~(size_t)3;
  } else if (kx_simd_forced() != KX_SIMD_SCALAR) {
    for (; i + 2 <= n; i += 2) {
      const __m128d r = _mm_mul_pd(_mm_loadu_pd(deg + i), _mm_set1_pd(M_PI / 180.0));
      const Sleef___m128d_2 t = Sleef_cinz_sincosd2_u10sse2(r);
      _mm_storeu_pd(sn + i, t.x), _mm_storeu_pd(cs + i, t.y);
    }
  }
#endif
  for (; i < n; i++) {
    const Sleef_double_2 t = Sleef_cinz_sincosd1_u10purec(deg[i] * (M_PI / 180.0));
    sn[i] = t.x, cs[i] = t.y;
  }
}
