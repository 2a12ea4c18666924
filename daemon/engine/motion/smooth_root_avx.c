/* The root smoother's projection with AVX (smooth_root.c dispatches), built with -mavx: two
 * points a vector, lanes x, z, x, z. Each lane is the scalar code's operations in its order
 * (the squared distance's two products summed by hadd; no fused multiply-add), so the same
 * bits. */
#include <math.h>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>

#include "motion/smooth_root_avx.h"

int kx_smooth_project_avx(int n, const double *t, double *u, double *x, double rho, double inside) {
  const __m256d vin = _mm256_set1_pd(inside), margin = _mm256_set1_pd(KX_SMOOTH_MARGIN);
  const __m256d one = _mm256_set1_pd(1.0), relax = _mm256_set1_pd(KX_SMOOTH_OVERRELAX);
  const __m256d vrho = _mm256_set1_pd(rho);
  int k = 0;
  for (; k + 1 < n; k += 2) {
    const __m256d xv = _mm256_loadu_pd(x + 2 * k), uv = _mm256_loadu_pd(u + 2 * k);
    const __m256d tv = _mm256_loadu_pd(t + 2 * k);
    const __m256d d = _mm256_sub_pd(_mm256_add_pd(xv, uv), tv);
    const __m256d sq = _mm256_mul_pd(d, d);
    const __m256d ss = _mm256_hadd_pd(sq, sq); /* each point's dx² + dz², in both its lanes */
    __m256d z;
    if (_mm256_movemask_pd(_mm256_cmp_pd(ss, vin, _CMP_LE_OQ)) == 15) { /* both inside */
      z = _mm256_add_pd(d, tv);
    } else {
      const __m256d norm = _mm256_sqrt_pd(ss);
      const __m256d out = _mm256_cmp_pd(norm, margin, _CMP_GT_OQ);
      const __m256d f = _mm256_blendv_pd(one, _mm256_div_pd(margin, norm), out);
      z = _mm256_add_pd(_mm256_mul_pd(d, f), tv);
    }
    const __m256d un = _mm256_add_pd(uv, _mm256_mul_pd(relax, _mm256_sub_pd(xv, z)));
    _mm256_storeu_pd(u + 2 * k, un);
    _mm256_storeu_pd(x + 2 * k, _mm256_mul_pd(vrho, _mm256_sub_pd(z, un)));
  }
  return k;
}
#endif
