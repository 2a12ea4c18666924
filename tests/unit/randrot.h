/* Random rotations for the tests (a fixed-seed xorshift, so every run sees the same ones)
 * and the largest difference of two float arrays. Needs cmocka.h and motion/rotation.h. */
#ifndef KX_TEST_RANDROT_H
#define KX_TEST_RANDROT_H

#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#include "motion/rotation.h"

static uint64_t rng = 0x243f6a8885a308d3ull;
static inline double rnd(void) {
  rng ^= rng << 13;
  rng ^= rng >> 7;
  rng ^= rng << 17;
  return (double)(rng >> 11) / 9007199254740992.0;
}

static inline void random_rot_f32(float out[9]) {
  double aa[3] = {rnd() * 2 - 1, rnd() * 2 - 1, rnd() * 2 - 1}, m[9];
  for (int i = 0; i < 3; i++) aa[i] *= 1.5;
  kx_axis_angle_to_mat3(aa, m);
  kx_mat3_to_f32(m, out);
}

static inline float *random_rots(size_t n) {
  float *r = malloc(n * 9 * sizeof(float));
  assert_non_null(r);
  for (size_t i = 0; i < n; i++) random_rot_f32(r + i * 9);
  return r;
}

static inline double max_diff_f32(const float *a, const float *b, size_t n) {
  double w = 0;
  for (size_t i = 0; i < n; i++) w = fmax(w, fabs((double)a[i] - (double)b[i]));
  return w;
}

#endif
