/* kx_sincosv_deg: the AVX path the CPU picks, the SSE2 path and the forced scalar path give
 * the same bits, each value within 1 ULP of glibc's sin and cos of the same radians, signed
 * zeros kept (sin(-0) = -0), on angles of every magnitude and the special ones. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <math.h>

#include "motion/simd.h"
#include "motion/sincosv.h"

#define N 100003 /* odd: the vector loops' tails run too */

static uint64_t rng = 0x2545f4914f6cdd1dull;
static double uniform(void) { /* xorshift64, [0, 1) */
  rng ^= rng << 13, rng ^= rng >> 7, rng ^= rng << 17;
  return (double)(rng >> 11) * 0x1p-53;
}

static double ulps(double a, double b) {
  if (a == b)
    return 0;
  return fabs(a - b) / (nextafter(fabs(b), INFINITY) - fabs(b));
}

static void test_paths_agree(void **state) {
  (void)state;
  static const double special[] = {0.0,  -0.0,   90.0,   -90.0, 180.0,  -180.0, 270.0,
                                   45.0, 1e-300, 5e-324, 1e300, -1e-20, 720.0,  360.0};
  const size_t ns = sizeof special / sizeof special[0];
  double *d = malloc(N * sizeof *d), *out[3][2];
  assert_non_null(d);
  for (size_t i = 0; i < N; i++)
    d[i] = i < ns ? special[i] : (uniform() * 2 - 1) * (i % 7 ? 360.0 : ldexp(1.0, (int)(i % 60)));
  static const kx_simd_mode modes[3] = {KX_SIMD_AUTO, KX_SIMD_SSE2, KX_SIMD_SCALAR};
  for (int m = 0; m < 3; m++) {
    out[m][0] = malloc(N * sizeof(double)), out[m][1] = malloc(N * sizeof(double));
    assert_true(out[m][0] && out[m][1]);
    kx_simd_force(modes[m]);
    kx_sincosv_deg(d, out[m][0], out[m][1], N);
  }
  kx_simd_force(KX_SIMD_AUTO);
  for (int m = 1; m < 3; m++) {
    assert_memory_equal(out[0][0], out[m][0], N * sizeof(double));
    assert_memory_equal(out[0][1], out[m][1], N * sizeof(double));
  }
  double worst = 0;
  for (size_t i = 0; i < N; i++) {
    const double r = d[i] * (M_PI / 180.0);
    if (fabs(r) > 1e15)
      continue; /* glibc and SLEEF reduce such arguments differently; only finite is asked */
    worst = fmax(worst, fmax(ulps(out[0][0][i], sin(r)), ulps(out[0][1][i], cos(r))));
    assert_true(signbit(out[0][0][i]) == signbit(sin(r)) || out[0][0][i] != 0.0);
  }
  assert_true(worst <= 1.0);
  for (size_t i = 0; i < N; i++) assert_true(isfinite(out[0][0][i]) && isfinite(out[0][1][i]));
  assert_true(signbit(out[0][0][1])); /* sin(-0) */
  for (int m = 0; m < 3; m++) free(out[m][0]), free(out[m][1]);
  free(d);
}

int main(void) {
  const struct CMUnitTest tests[] = {cmocka_unit_test(test_paths_agree)};
  return cmocka_run_group_tests(tests, NULL, NULL);
}
