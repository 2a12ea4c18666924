/* The BVH reader's rotations (bvh_read.c): a joint's Zrotation Yrotation Xrotation, taken in
 * closed form, must give the bits of the product of its three axis rotations (from
 * kx_sincosv_deg's sines and cosines) as kx_mat3_mul sums them, signed zeros included, for angles that make exact zeros (0, -0, 90, 180),
 * tiny and huge ones. A SOMA hierarchy in the standard T-pose is written here so each local
 * rotation is the file's own (L = L'). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <math.h>
#include <string.h>

#include <cmocka.h>

#include "import/import.h"
#include "motion/rotation.h"
#include "motion/sincosv.h"
#include "motion/skeleton.h"

#define FRAMES 400

typedef struct text {
  char *s;
  size_t n, cap;
} text;

static void add(text *t, const char *fmt, ...) {
  va_list ap;
  if (!t->s) {
    t->s = malloc(t->cap = 1 << 16);
    assert_non_null(t->s);
  }
  for (;;) {
    va_start(ap, fmt);
    int k = vsnprintf(t->s + t->n, t->cap - t->n, fmt, ap);
    va_end(ap);
    assert_true(k >= 0);
    if ((size_t)k < t->cap - t->n) {
      t->n += (size_t)k;
      return;
    }
    t->cap = t->cap * 2 + (size_t)k + 64;
    t->s = realloc(t->s, t->cap);
    assert_non_null(t->s);
  }
}

/* Joint k's block and its children's, depth first; order[] gets the joints as written. */
static void block(text *t, const kx_skeleton *s, int k, int *order, int *n) {
  const int par = s->parents[k];
  double off[3];
  for (int c = 0; c < 3; c++)
    off[c] = par < 0 ? 0.0 : (s->neutral_joints[k][c] - s->neutral_joints[par][c]) * 100.0;
  add(t, "%s %s\n{\nOFFSET %.6f %.6f %.6f\n", par < 0 ? "ROOT" : "JOINT", s->joint_names[k], off[0],
      off[1], off[2]);
  add(t, par < 0 ? "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n"
                 : "CHANNELS 3 Zrotation Yrotation Xrotation\n");
  order[(*n)++] = k;
  for (int c = 0; c < s->num_joints; c++)
    if (s->parents[c] == k)
      block(t, s, c, order, n);
  add(t, "}\n");
}

static uint64_t state_ = 0x9e3779b97f4a7c15ull;
static uint64_t rnd(void) {
  state_ ^= state_ << 13, state_ ^= state_ >> 7, state_ ^= state_ << 17;
  return state_;
}

/* Half the angles special (their sines or cosines exact zeros, or products that underflow),
 * the rest any double or float32 in (-360, 360). */
static double angle(int huge) {
  static const double sp[] = {0.0,  -0.0,   90.0,    -90.0,  180.0,  -180.0, 270.0, 360.0, -360.,
                              45.0, 1e-300, -1e-300, 5e-324, 1e-160, 1e300,  720.0, 1e-20, -1e-170};
  const uint64_t k = rnd() % 4;
  if (k < 2) {
    const double a = sp[rnd() % (sizeof sp / sizeof sp[0])];
    return huge || fabs(a) < 1e30 ? a : 1.0;
  }
  const double d = (double)(rnd() >> 11) / 9007199254740992.0 * 720.0 - 360.0;
  return k == 2 ? d : (double)(float)d;
}

static void axis(int ax, double deg, double E[9]) {
  double cs, sn; /* the reader's sines and cosines */
  kx_sincosv_deg(&deg, &sn, &cs, 1);
  const int u = (ax + 1) % 3, w = (ax + 2) % 3;
  memset(E, 0, 9 * sizeof(double));
  E[0] = E[4] = E[8] = 1.0;
  E[u * 3 + u] = cs, E[u * 3 + w] = -sn, E[w * 3 + u] = sn, E[w * 3 + w] = cs;
}

static void rotations_are_the_products(int huge) {
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SOMA77);
  const int J = s->num_joints;
  int order[128], n = 0;
  text t = {0};
  add(&t, "HIERARCHY\n");
  block(&t, s, 0, order, &n);
  assert_int_equal(n, J);
  add(&t, "MOTION\nFrames: %d\nFrame Time: 0.033333\n", FRAMES);
  double *deg = malloc(sizeof(double) * FRAMES * J * 3); /* [t][k][z y x] */
  assert_non_null(deg);
  for (int f = 0; f < FRAMES; f++) {
    add(&t, "1.5 90.25 -3.0");
    for (int i = 0; i < J; i++) {
      double *a = deg + ((size_t)f * J + order[i]) * 3;
      for (int c = 0; c < 3; c++) add(&t, " %.17g", a[c] = angle(huge));
    }
    add(&t, "\n");
  }
  kx_imported im;
  kx_error err;
  kx_import_options o = {0};
  o.bvh_rest = KX_BVH_REST_STANDARD;
  assert_int_equal(kx_import_bvh(t.s, t.n, &o, &im, &err), 0);
  const float *local = im.motions[0].local_rot_mats;
  static const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  int differ = 0, zeros = 0;
  for (int f = 0; f < FRAMES; f++)
    for (int k = 0; k < J; k++) {
      const double *a = deg + ((size_t)f * J + k) * 3;
      double R[9], E[9];
      memcpy(R, I, sizeof R);
      for (int c = 0; c < 3; c++) {
        axis(2 - c, a[c], E);
        kx_mat3_mul(R, E, R);
      }
      if (s->parents[k] < 0)
        kx_mat3_mul(I, R, R); /* under the root's identity frame */
      float want[9];
      kx_mat3_to_f32(R, want);
      const float *got = local + ((size_t)f * J + k) * 9;
      differ += memcmp(want, got, sizeof want) != 0;
      for (int i = 0; i < 9; i++) zeros += want[i] == 0.0f;
    }
  assert_int_equal(differ, 0);
  assert_true(zeros > 1000); /* the zeros' signs were put to the test */
  /* the file's angles are kept only when every one is within float32 */
  assert_int_equal(im.motions[0].n_extras, huge ? 0 : 4);
  kx_imported_free(&im);
  free(deg);
  free(t.s);
}

static void test_rotations_are_the_products(void **st) {
  (void)st;
  rotations_are_the_products(0);
}

/* 1e300 degrees among the angles: the rotations still read, the angles not kept */
static void test_huge_angles(void **st) {
  (void)st;
  rotations_are_the_products(1);
}

int main(void) {
  const struct CMUnitTest tests[] = {cmocka_unit_test(test_rotations_are_the_products),
                                     cmocka_unit_test(test_huge_angles)};
  return cmocka_run_group_tests(tests, NULL, NULL);
}
