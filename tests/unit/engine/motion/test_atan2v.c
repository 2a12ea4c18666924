/* kx_atan2v and what is built on it: the vector path the CPU picks, the SSE2 path and the
 * forced scalar path give the same bits (angles, batched Euler angles, whole BVH files), each angle within
 * 1 ULP of glibc's atan2; kx_atan2v_f32 (the 3.5-ULP atan2 first) rounds to kx_atan2v's
 * float32 on every pair, those right at a float32 rounding boundary included; and the batched Euler angles follow kx_mat3_to_euler_zyx_deg's
 * rules (gimbal lock, the degenerate m7 = m8 = 0) to within 1e-12 degrees. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <math.h>

#include "motion/atan2v.h"
#include "motion/simd.h"
#include "export/formats.h"
#include "motion/motion.h"
#include "motion/rotation.h"
#include "export/sink.h"

#define N_PAIRS 200003 /* odd: the vector loops' tails run too */

static uint64_t rng = 88172645463325252ull;
static double uniform(void) { /* xorshift64, [0, 1) */
  rng ^= rng << 13, rng ^= rng >> 7, rng ^= rng << 17;
  return (double)(rng >> 11) * 0x1p-53;
}

/* Random pairs of every sign and many magnitudes, and the special values. */
static void fill_pairs(double *y, double *x, size_t n) {
  static const double special[] = {0.0,    -0.0,  1.0,    -1.0, 1e-300, -1e-300,
                                   5e-324, 1e300, -1e300, 0.5,  3.0,    -2.0};
  const size_t ns = sizeof special / sizeof special[0];
  size_t i = 0;
  for (size_t a = 0; a < ns; a++)
    for (size_t b = 0; b < ns; b++, i++) y[i] = special[a], x[i] = special[b];
  for (; i < n; i++) {
    double e = ldexp(1.0, (int)(uniform() * 40) - 20);
    y[i] = (uniform() * 2 - 1) * (i % 3 ? 1.0 : e);
    x[i] = (uniform() * 2 - 1) * (i % 5 ? 1.0 : e);
  }
}

static double ulps(double a, double b) {
  if (a == b)
    return 0;
  return fabs(a - b) / (nextafter(fabs(b), INFINITY) - fabs(b));
}

static void test_paths_agree(void **state) {
  (void)state;
  double *y = malloc(N_PAIRS * sizeof *y), *x = malloc(N_PAIRS * sizeof *x);
  double *v = malloc(N_PAIRS * sizeof *v), *s = malloc(N_PAIRS * sizeof *s);
  assert_true(y && x && v && s);
  fill_pairs(y, x, N_PAIRS);
  const char *path = kx_simd_path();
  kx_atan2v(y, x, v, N_PAIRS);
  kx_simd_force(KX_SIMD_SCALAR);
  assert_string_equal(kx_simd_path(), "scalar");
  kx_atan2v(y, x, s, N_PAIRS);
  assert_memory_equal(v, s, N_PAIRS * sizeof *v);
  kx_simd_force(KX_SIMD_SSE2); /* the path of x86 CPUs without AVX */
  kx_atan2v(y, x, s, N_PAIRS);
  kx_simd_force(KX_SIMD_AUTO);
  assert_memory_equal(v, s, N_PAIRS * sizeof *v);
  double worst = 0;
  for (size_t i = 0; i < N_PAIRS; i++) {
    double u = ulps(v[i], atan2(y[i], x[i]));
    if (u > worst)
      worst = u;
    if (u > 1.0)
      fail_msg("atan2(%a, %a): %a, glibc %a (%.2f ULP)", y[i], x[i], v[i], atan2(y[i], x[i]), u);
  }
  print_message("path %s: %d angles equal to the scalar path's, worst %.2f ULP from glibc\n", path,
                N_PAIRS, worst);
  free(y), free(x), free(v), free(s);
}

/* The float32 of kx_atan2v on random pairs, on float32 pairs (the BVH's Z and X), and on
 * pairs whose angle is within ~1e-16 of the midpoint of two float32 angles, where the
 * 3.5-ULP angle alone could round the other way. */
static void test_f32_rounds_as_double(void **state) {
  (void)state;
  enum { N = 3 * 200003 };
  double *y = malloc(N * sizeof *y), *x = malloc(N * sizeof *x), *v = malloc(N * sizeof *v);
  float *f = malloc(N * sizeof *f), *fs = malloc(N * sizeof *fs);
  assert_true(y && x && v && f && fs);
  const size_t third = N / 3;
  fill_pairs(y, x, third);
  for (size_t i = third; i < 2 * third; i++) {
    const double a = (uniform() * 2 - 1) * M_PI, r = i % 7 ? 1.0 : uniform() * 2;
    y[i] = (float)(r * sin(a)), x[i] = (float)(r * cos(a));
  }
  size_t near = 0;
  for (size_t i = 2 * third; i < N; i++) {
    const float lo = (float)((uniform() * 2 - 1) * M_PI), hi = nextafterf(lo, INFINITY);
    const double mid = ((double)lo + (double)hi) / 2, r = i % 3 ? 1.0 : 0.25 + uniform();
    y[i] = r * sin(mid), x[i] = r * cos(mid);
  }
  kx_atan2v(y, x, v, N);
  kx_atan2v_f32(y, x, f, N);
  for (size_t i = 0; i < N; i++) {
    if (memcmp(&f[i], &(float){(float)v[i]}, sizeof(float)) != 0)
      fail_msg("atan2(%a, %a): %a, the double's float32 %a", y[i], x[i], (double)f[i],
               (double)(float)v[i]);
    /* the midpoint pairs: the double angle within 2^-40 of a rounding boundary */
    const double up = (double)nextafterf(f[i], INFINITY), dn = (double)nextafterf(f[i], -INFINITY);
    near += i >= 2 * third && (fabs(v[i] - (f[i] + up) / 2) < fabs(v[i]) * 0x1p-40 ||
                               fabs(v[i] - (f[i] + dn) / 2) < fabs(v[i]) * 0x1p-40);
  }
  assert_true(near > third / 2); /* the hard cases were hard */
  kx_simd_force(KX_SIMD_SCALAR);
  kx_atan2v_f32(y, x, fs, N);
  assert_memory_equal(f, fs, N * sizeof *f);
  kx_simd_force(KX_SIMD_AVX); /* the 4-lane loop of CPUs without AVX-512 */
  kx_atan2v_f32(y, x, fs, N);
  kx_simd_force(KX_SIMD_AUTO);
  assert_memory_equal(f, fs, N * sizeof *f);
  print_message("path %s: %d float32 angles, %zu of them at a rounding boundary\n", kx_simd_path(),
                N, near);
  free(y), free(x), free(v), free(f), free(fs);
}

/* Rotations of every kind, the two gimbal-locked ones, and a matrix (not a rotation) whose
 * m7 = m8 = 0 with cy > 0, where z needs x itself. */
static void test_euler_batch_follows_the_rules(void **state) {
  (void)state;
  enum { N = 1000 };
  double *m = malloc(N * 9 * sizeof *m), *zv = malloc(N * 3 * sizeof *zv);
  double *zs = malloc(N * 3 * sizeof *zs);
  assert_true(m && zv && zs);
  for (int i = 0; i < N; i++) {
    double zyx[3] = {uniform() * 360 - 180, uniform() * 180 - 90, uniform() * 360 - 180};
    if (i % 10 == 1)
      zyx[1] = 90.0;
    if (i % 10 == 2)
      zyx[1] = -90.0;
    kx_euler_zyx_deg_to_mat3(zyx, m + 9 * i);
  }
  const double degenerate[9] = {0.6, 0.8, 0.0, -0.8, 0.6, 0.0, 0.0, 0.0, 0.0};
  memcpy(m + 9 * 7, degenerate, sizeof degenerate);
  kx_mat3_to_euler_zyx_deg_n(m, N, zv);
  kx_simd_force(KX_SIMD_SCALAR);
  kx_mat3_to_euler_zyx_deg_n(m, N, zs);
  kx_simd_force(KX_SIMD_AUTO);
  assert_memory_equal(zv, zs, N * 3 * sizeof *zv);
  for (int i = 0; i < N; i++) {
    double want[3];
    kx_mat3_to_euler_zyx_deg(m + 9 * i, want);
    for (int c = 0; c < 3; c++)
      if (!(fabs(zv[3 * i + c] - want[c]) <= 1e-12))
        fail_msg("matrix %d angle %d: %.17g, one at a time %.17g", i, c, zv[3 * i + c], want[c]);
  }
  free(m), free(zv), free(zs);
}

/* A somaskel30 clip with every joint turning, exported as BVH on either path. */
static char *bvh_of(const kx_motion *m, size_t *len) {
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  kx_option_set o;
  kx_options_init(&o);
  kx_error err;
  if (kx_export_bvh(m, &o, &ms.base, &err) != 0)
    fail_msg("bvh: %s", err.message);
  *len = ms.len;
  char *out = malloc(ms.len);
  assert_non_null(out);
  memcpy(out, ms.data, ms.len);
  kx_mem_sink_release(&ms);
  return out;
}

static int has_text(const char *s, size_t n, const char *want) {
  const size_t k = strlen(want);
  for (size_t i = 0; i + k <= n; i++)
    if (memcmp(s + i, want, k) == 0)
      return 1;
  return 0;
}

static void test_bvh_same_on_both_paths(void **state) {
  (void)state;
  enum { T = 40, J = 30 };
  float *rot = malloc(sizeof(float) * T * J * 9);
  assert_non_null(rot);
  for (int t = 0; t < T; t++)
    for (int j = 0; j < J; j++) {
      double aa[3], r[9];
      for (int k = 0; k < 3; k++) aa[k] = 1.4 * sin(0.21 * t + 1.3 * j + 2.1 * k);
      kx_axis_angle_to_mat3(aa, r);
      kx_mat3_to_f32(r, rot + ((size_t)t * J + j) * 9);
    }
  const uint64_t shape[4] = {T, J, 3, 3};
  kx_array_view a = {"local_rot_mats", KX_DT_F4, 4, shape, rot};
  kx_motion_input in = {
      .skeleton = KX_SKEL_SOMA30, .T = T, .fps = 30.0, .n_arrays = 1, .arrays = &a};
  kx_motion m;
  kx_error err;
  if (kx_motion_build(&in, &m, &err) != 0)
    fail_msg("%s", err.message);
  /* a root beyond float32 centimetres (the double path) and roots from 1000 cm up (the
   * numbers' scalar code): the AVX-512 line writer hands those on */
  m.root_positions[3 * 5] = 3e38f;
  m.root_positions[3 * 9 + 1] = -50.0f;
  m.root_positions[3 * 23 + 2] = 123456.7f;
  size_t lv, ls;
  char *v = bvh_of(&m, &lv);
  assert_true(has_text(v, lv, "e+40 ") && has_text(v, lv, " -5000.0 "));
  kx_simd_force(KX_SIMD_SCALAR);
  char *s = bvh_of(&m, &ls);
  assert_int_equal(lv, ls);
  assert_memory_equal(v, s, lv);
  free(s);
  kx_simd_force(KX_SIMD_AVX); /* AVX without AVX-512: 8 frames a block, 4 atan2 a call */
  s = bvh_of(&m, &ls);
  kx_simd_force(KX_SIMD_AUTO);
  assert_int_equal(lv, ls);
  assert_memory_equal(v, s, lv);
  assert_true(lv > (size_t)T * J * 3 * 9); /* the motion lines are there */
  free(v), free(s), free(rot);
  kx_motion_free(&m);
}

/* One lane in each 8 a few units in the last place (up to 24) from a float32 rounding tie,
 * the others anywhere: the vector paths take the 3.5-ULP angle's float32 for a whole
 * vector unless a lane is near a tie, so a nearness test too narrow shows here (the
 * midpoint pairs above come in whole vectors of exact ties). */
static void test_f32_near_ties_one_a_vector(void **state) {
  (void)state;
  enum { N = 400000 };
  double *y = malloc(N * sizeof *y), *x = malloc(N * sizeof *x), *v = malloc(N * sizeof *v);
  float *f = malloc(N * sizeof *f);
  assert_true(y && x && v && f);
  for (size_t i = 0; i < N; i++) {
    double a = (uniform() * 2 - 1) * M_PI;
    if (i % 8 == (i / 8) % 8) {
      const float lo = (float)a, hi = nextafterf(lo, INFINITY);
      a = ((double)lo + (double)hi) / 2;
      for (int k = (int)(uniform() * 49) - 24; k != 0; k += k > 0 ? -1 : 1)
        a = nextafter(a, k > 0 ? INFINITY : -INFINITY);
    }
    y[i] = sin(a), x[i] = cos(a);
  }
  kx_atan2v(y, x, v, N);
  kx_atan2v_f32(y, x, f, N);
  for (size_t i = 0; i < N; i++)
    if (memcmp(&f[i], &(float){(float)v[i]}, sizeof(float)) != 0)
      fail_msg("atan2(%a, %a): %a, the double's float32 %a", y[i], x[i], (double)f[i],
               (double)(float)v[i]);
  free(y), free(x), free(v), free(f);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_paths_agree),
      cmocka_unit_test(test_f32_rounds_as_double),
      cmocka_unit_test(test_f32_near_ties_one_a_vector),
      cmocka_unit_test(test_euler_batch_follows_the_rules),
      cmocka_unit_test(test_bvh_same_on_both_paths),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
