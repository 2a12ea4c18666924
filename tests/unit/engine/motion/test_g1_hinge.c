/* G1 hinges (g1_hinge.h): the rotation built for an angle gives that angle back under the
 * same rule, as the exporter computes it from the stored float32 matrix, over the whole
 * turn (the tilted hinges past 90° included, where Kimodo's rule jumps); that rotation lies
 * on the robot's hinge; and Kimodo's own reader, which turns about the tilted axis, is not
 * inverted by Kimodo's rule there. The closed form (kx_g1_hinge_rotation_near) is within
 * float32 rounding of the solved rotation. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "motion/g1_hinge.h"
#include "motion/rotation.h"

#define FLOAT32_STEP 1e-7 /* angles a float32 matrix on the hinge can reach are ~6e-8 apart */

static double angle_of(const kx_g1_hinge_frame *h, const float L[9], kx_g1_rule rule) {
  return kx_g1_hinge_angle_of(h, L, rule);
}

static void rebuild_then_project(void **state) {
  (void)state;
  const kx_g1_frames *g = kx_g1_frames_get();
  int tilted = 0;
  for (int r = 0; r < 2; r++) {
    const kx_g1_rule rule = r ? KX_G1_RULE_EXACT : KX_G1_RULE_KIMODO;
    for (int i = 0; i < KX_G1_HINGES; i++) {
      const kx_g1_hinge_frame *h = &g->h[i];
      tilted += h->tilted && r == 0;
      /* Kimodo's rule reaches |θ| up to scale·π plus its jump π·|a_f[o]| */
      double reach = rule == KX_G1_RULE_EXACT
                         ? M_PI
                         : fmin(M_PI, h->scale * M_PI + M_PI * fabs(h->af[(h->axis + 2) % 3]));
      double worst = 0;
      for (double th = -reach + 0.005; th <= reach - 0.005; th += 0.0123) {
        float L[9];
        kx_g1_hinge_rotation(h, th, rule, L);
        double d = fabs(angle_of(h, L, rule) - th);
        if (d > worst)
          worst = d;
        /* on the hinge: F·L is a turn about a_k (up to the 1e-5 rad branch pre-turn) */
        double Ld[9], Lp[9], aa[3], R[9];
        kx_mat3_from_f32(L, Ld);
        kx_mat3_mul(h->F, Ld, Lp);
        double twist = kx_g1_hinge_angle(h, Lp, KX_G1_RULE_EXACT);
        for (int c = 0; c < 3; c++) aa[c] = twist * h->ak[c];
        kx_axis_angle_to_mat3(aa, R);
        assert_true(kx_mat3_angle_between(R, Lp) < 2e-5);
      }
      if (worst > FLOAT32_STEP)
        print_error("hinge %d rule %d: worst %.3g rad\n", i, r, worst);
      assert_true(worst <= FLOAT32_STEP);
    }
  }
  assert_int_equal(tilted, 4); /* hip rolls, shoulder pitches */
}

/* The closed form gives back θ (wrapped under exact) as the angle it stands for, and its
 * stored matrix's angle is θ to float32 rounding, over the same range. */
static void near_is_within_float32(void **state) {
  (void)state;
  const kx_g1_frames *g = kx_g1_frames_get();
  int closed = 0;
  for (int r = 0; r < 2; r++) {
    const kx_g1_rule rule = r ? KX_G1_RULE_EXACT : KX_G1_RULE_KIMODO;
    for (int i = 0; i < KX_G1_HINGES; i++) {
      const kx_g1_hinge_frame *h = &g->h[i];
      const double reach = rule == KX_G1_RULE_EXACT ? M_PI : h->scale * M_PI;
      for (double th = -reach + 0.005; th <= reach - 0.005; th += 0.0123) {
        float L[9], S[9];
        const double w = kx_g1_hinge_rotation_near(h, th, rule, L);
        const double solved = kx_g1_hinge_rotation(h, th, rule, S);
        assert_true(fabs(angle_of(h, L, rule) - w) <= 2 * FLOAT32_STEP);
        assert_true(fabs(w - solved) <= 2 * FLOAT32_STEP);
        closed += w == th;
      }
    }
  }
  assert_true(closed > 1000); /* most values take the closed form */
}

static void kimodo_reader_drifts_on_tilted_hinges(void **state) {
  (void)state;
  const kx_g1_frames *g = kx_g1_frames_get();
  for (int i = 0; i < KX_G1_HINGES; i++) {
    const kx_g1_hinge_frame *h = &g->h[i];
    float L[9];
    kx_g1_hinge_rotation_kimodo_reader(h, 1.0, L);
    double d = fabs(angle_of(h, L, KX_G1_RULE_KIMODO) - 1.0);
    if (h->tilted)
      assert_true(d > 1e-4);
    else
      assert_true(d <= FLOAT32_STEP);
  }
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(rebuild_then_project),
      cmocka_unit_test(near_is_within_float32),
      cmocka_unit_test(kimodo_reader_drifts_on_tilted_hinges),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
