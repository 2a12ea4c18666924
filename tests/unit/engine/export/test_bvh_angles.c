/* BVH exporter, its Euler angles on synthetic somaskel77 motions whose BVH-space rotations
 * are known: gimbal-lock round trips, unwrapped channels, a continuous T-pose, and the
 * kept angles (bvh_rotations, both bvh_euler modes). */
#include <errno.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <cmocka.h>

#include "export/formats.h"
#include "motion/motion.h"
#include "import/npz_read.h"
#include "export/numfmt.h"
#include "motion/rotation.h"
#include "motion/skeleton.h"
#include "bvhtest.h"
#include "testutil.h"

/* A somaskel77 motion (local rotations given) whose BVH-space local rotations L'[t][j] are
 * `want` (row-major 3x3, double): L = S[p] L' S[j]ᵀ (Hips: G = L' S[0]ᵀ); with bvh_space 0
 * the locals are `want` themselves. */
static void motion_from_locals(int T, const double *want, double fps, int bvh_space, kx_motion *m) {
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SOMA77);
  int J = 77;
  size_t rot_n = (size_t)T * J * 9 * 4, root_n = (size_t)T * 3 * 4;
  uint8_t *payload = calloc(1, rot_n + root_n);
  assert_non_null(payload);
  float *loc = (float *)payload, *root = (float *)(payload + rot_n);
  for (int t = 0; t < T; t++) {
    root[t * 3 + 0] = 0.01f * (float)t;
    root[t * 3 + 1] = 0.9f;
    root[t * 3 + 2] = -0.02f * (float)t;
    for (int j = 0; j < J; j++) {
      const double *lp = want + ((size_t)t * J + j) * 9;
      double sj[9], sp[9], tmp[9], l[9];
      kx_mat3_from_f32(s->t_pose_global_offsets[j], sj);
      kx_mat3_mul_nt(lp, sj, tmp); /* L' S[j]ᵀ */
      if (!bvh_space) {
        memcpy(l, lp, sizeof l);
      } else if (s->parents[j] < 0) {
        memcpy(l, tmp, sizeof l);
      } else {
        kx_mat3_from_f32(s->t_pose_global_offsets[s->parents[j]], sp);
        kx_mat3_mul(sp, tmp, l);
      }
      kx_mat3_to_f32(l, loc + ((size_t)t * J + j) * 9);
    }
  }
  const uint64_t rot_shape[4] = {(uint64_t)T, 77, 3, 3}, root_shape[2] = {(uint64_t)T, 3};
  const kx_array_view views[2] = {
      {.name = "local_rot_mats", .dtype = KX_DT_F4, .ndim = 4, .shape = rot_shape, .data = payload},
      {.name = "root_positions",
       .dtype = KX_DT_F4,
       .ndim = 2,
       .shape = root_shape,
       .data = payload + rot_n},
  };
  kx_motion_input in = {
      .skeleton = KX_SKEL_SOMA77, .T = T, .fps = fps, .n_arrays = 2, .arrays = views};
  kx_error err = {0};
  if (kx_motion_build(&in, m, &err) < 0)
    fail_msg("motion: %s", err.message);
  free(payload);
}

static void motion_from_bvh_locals(int T, const double *want, double fps, kx_motion *m) {
  motion_from_locals(T, want, fps, 1, m);
}

/* The text with bvh_euler `euler` ("wrapped", the default, is Kimodo's). */
static char *export_text_euler(const kx_motion *m, const char *euler) {
  kx_option_set o;
  kx_options_init(&o);
  kx_options_set_choice(&o, "bvh_euler", euler, NULL);
  return export_text_opts(m, &o, NULL);
}

/* Every joint passes through Y = ±90° (and just beside it) with arbitrary Z and X: the
 * printed angles must rebuild the intended rotation. With bvh_euler unwrapped (double
 * precision, a gimbal-lock rule) everywhere within 0.01°. Kimodo's float32 rule (wrapped)
 * has no gimbal-lock case: X = atan2(R21, R22) and Z = atan2(R10, R00) divide float32
 * rounding (~1e-6 after the chain) by cos y, so at 89.99 the rebuilt rotation is already
 * ~1.4° off and at 90 Z and X are noise (Kimodo's own text); every angle is still finite and
 * within ±180, and away from the lock (45, 0 here) within 0.025°: this motion comes as a
 * request, so its locals are generate.py's, taken from float32 globals (Kimodo's two paths
 * differ by up to 0.007° on the examples; 0.011° here, on a thumb's end). */
static void test_gimbal_lock_round_trip(void **state) {
  (void)state;
  static const double ys[] = {90.0,         -90.0, 89.9999, -89.9999, 90.0 - 1e-9,
                              -90.0 + 1e-9, 89.99, -89.99,  45.0,     0.0};
  const int ny = (int)(sizeof ys / sizeof ys[0]);
  int T = 3 * ny, J = 77;
  double *want = malloc(sizeof(double) * 9 * (size_t)T * J);
  assert_non_null(want);
  for (int t = 0; t < T; t++)
    for (int j = 0; j < J; j++) {
      double zyx[3] = {fmod(37.0 * j + 11.0 * t, 350.0) - 175.0, ys[(t + j) % ny],
                       fmod(53.0 * j + 7.0 * t, 340.0) - 170.0};
      kx_euler_zyx_deg_to_mat3(zyx, want + ((size_t)t * J + j) * 9);
    }
  kx_motion m;
  motion_from_bvh_locals(T, want, 30.0, &m);
  const kx_skeleton *s = m.skel;
  for (int kimodo = 0; kimodo < 2; kimodo++) {
    char *text = export_text_euler(&m, kimodo ? "wrapped" : "unwrapped");
    bvh_doc d;
    bvh_parse(text, &d);
    assert_int_equal(d.frames, T);
    double worst = 0;
    for (int t = 0; t < T; t++)
      for (int j = 0; j < J; j++) {
        const double y = ys[(t + j) % ny];
        const int i = bvh_find(&d, s->joint_names[j]);
        double r[9];
        bvh_local_rot(&d, i, t, r);
        double deg = kx_mat3_angle_between(r, want + ((size_t)t * J + j) * 9) * 180.0 / M_PI;
        const double *v = d.values + (size_t)t * d.per_frame + d.first_value[i] + (j ? 0 : 3);
        for (int c = 0; c < 3; c++)
          if (kimodo && !(fabs(v[c]) <= 180.0))
            fail_msg("Kimodo's frame %d joint %s: angle %g", t, s->joint_names[j], v[c]);
        if (kimodo && fabs(y) > 60.0)
          continue;
        worst = deg > worst ? deg : worst;
        if (deg > (kimodo ? 0.025 : 0.01))
          fail_msg("%s frame %d joint %s (y %.9g): rebuilt rotation off by %.5f deg",
                   kimodo ? "Kimodo's" : "unwrapped", t, s->joint_names[j], y, deg);
      }
    print_message("gimbal lock (%s): worst rebuilt rotation error %.2e deg\n",
                  kimodo ? "Kimodo's float32, |y| <= 45" : "unwrapped", worst);
    free(d.values);
    free(text);
  }
  /* the extraction itself, in double at exactly ±90 */
  for (int k = 0; k < 2; k++) {
    double zyx[3] = {33.0, k ? -90.0 : 90.0, -71.0}, r[9], back[3], r2[9];
    kx_euler_zyx_deg_to_mat3(zyx, r);
    kx_mat3_to_euler_zyx_deg(r, back);
    kx_euler_zyx_deg_to_mat3(back, r2);
    assert_true(kx_mat3_angle_between(r, r2) < 1e-9);
    assert_true(fabs(back[1] - zyx[1]) < 1e-6);
  }
  free(want);
  kx_motion_free(&m);
}

/* Hips spinning about Z by 25° a frame: with bvh_euler unwrapped the Z channel keeps
 * growing past 180° instead of jumping back by 360°; Kimodo's (wrapped) jumps back. */
static void test_channels_unwrapped(void **state) {
  (void)state;
  int T = 40, J = 77;
  double *want = calloc((size_t)T * J * 9, sizeof(double));
  assert_non_null(want);
  for (int t = 0; t < T; t++)
    for (int j = 0; j < J; j++) {
      double zyx[3] = {j == 0 ? 25.0 * t : 0.0, 0.0, 0.0};
      kx_euler_zyx_deg_to_mat3(zyx, want + ((size_t)t * J + j) * 9);
    }
  kx_motion m;
  motion_from_bvh_locals(T, want, 24.0, &m);
  for (int kimodo = 0; kimodo < 2; kimodo++) {
    char *text = export_text_euler(&m, kimodo ? "wrapped" : "unwrapped");
    bvh_doc d;
    bvh_parse(text, &d);
    assert_string_equal(d.frame_time, "0.041666666666666664");
    int hips = bvh_find(&d, "Hips");
    for (int t = 0; t < T; t++) {
      double z = d.values[(size_t)t * d.per_frame + d.first_value[hips] + 3];
      double wz = kimodo ? remainder(25.0 * t, 360.0) : 25.0 * t;
      if (fabs(z - wz) > 1e-3)
        fail_msg("%s frame %d: Hips Zrotation %.6f, want %.1f", kimodo ? "Kimodo's" : "unwrapped",
                 t, z, wz);
    }
    free(d.values);
    free(text);
  }
  free(want);
  kx_motion_free(&m);
}


/* bvh_rest standard_tpose: OFFSETs from the neutral joints (cm), channels the local
 * rotations as they are; with bvh_euler continuous a Y sweep through 90° keeps Z and X at 0
 * (the wrapped angles flip them by 180°), and every frame rebuilds the same rotation. */
static void test_tpose_continuous(void **state) {
  (void)state;
  int T = 45, J = 77;
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SOMA77);
  const int spine = kx_skeleton_joint(s, "Spine1");
  double *want = calloc((size_t)T * J * 9, sizeof(double));
  assert_non_null(want);
  for (int t = 0; t < T; t++)
    for (int j = 0; j < J; j++) {
      double zyx[3] = {0.0, j == spine ? 4.0 * t : 0.0, 0.0};
      kx_euler_zyx_deg_to_mat3(zyx, want + ((size_t)t * J + j) * 9);
    }
  kx_motion m;
  motion_from_locals(T, want, 30.0, 0, &m);
  kx_option_set o;
  kx_options_init(&o);
  kx_options_set_choice(&o, "bvh_rest", "standard_tpose", NULL);
  for (int cont = 0; cont < 2; cont++) {
    if (cont)
      kx_options_set_choice(&o, "bvh_euler", "continuous", NULL);
    char *text = export_text_opts(&m, &o, NULL);
    bvh_doc d;
    bvh_parse(text, &d);
    for (int j = 1; j < J; j++) {
      int i = bvh_find(&d, s->joint_names[j]);
      for (int k = 0; k < 3; k++) {
        double off = (s->neutral_joints[j][k] - s->neutral_joints[s->parents[j]][k]) * 100.0;
        /* Kimodo's (cont 0) are float32 centimetres: within 2e-6 at these lengths */
        if (fabs(d.offset[i][k] - off) > (cont ? 1e-6 : 3e-6))
          fail_msg("%s OFFSET[%d] %.6f, want %.6f", s->joint_names[j], k, d.offset[i][k], off);
      }
    }
    const int i = bvh_find(&d, "Spine1");
    double zmax = 0;
    for (int t = 0; t < T; t++) {
      const double *v = d.values + (size_t)t * d.per_frame + d.first_value[i];
      double r[9];
      bvh_local_rot(&d, i, t, r);
      double deg = kx_mat3_angle_between(r, want + ((size_t)t * J + spine) * 9) * 180 / M_PI;
      if (deg > 0.01)
        fail_msg("%s frame %d: %g %g %g is %.4f deg off", cont ? "continuous" : "wrapped", t, v[0],
                 v[1], v[2], deg);
      zmax = fmax(zmax, fabs(v[0]));
      if (cont && (fabs(v[0]) > 1e-4 || fabs(v[1] - 4.0 * t) > 1e-4 || fabs(v[2]) > 1e-4))
        fail_msg("continuous frame %d: %g %g %g, want 0 %g 0", t, v[0], v[1], v[2], 4.0 * t);
    }
    if (!cont)
      assert_true(zmax > 179.0); /* Kimodo's angles do flip here */
    free(d.values);
    free(text);
  }
  free(want);
  kx_motion_free(&m);
}

/* Kept angles (bvh_rotations): written where they rebuild the rotation, and the channel
 * state follows them. Hips spins about Z by 25° a frame; frames 10-19 keep the same
 * rotation two turns up (+720), the others keep angles 30° off (so they are decomposed).
 * Joint Spine1 sits at Y = 90 with a Z/X split of its own, which only the kept triple
 * gives back. unwrapped and continuous: the frames after 19 continue from +720; Kimodo's
 * (wrapped): each frame's own atan2 angle, kept ones written as kept. */
static void test_kept_angles(void **state) {
  (void)state;
  const int T = 30, J = 77, spine = kx_skeleton_joint(kx_skeleton_get(KX_SKEL_SOMA77), "Spine1");
  double *want = calloc((size_t)T * J * 9, sizeof(double));
  float *kept = calloc((size_t)T * J * 3, sizeof(float));
  assert_non_null(want);
  assert_non_null(kept);
  for (int t = 0; t < T; t++)
    for (int j = 0; j < J; j++) {
      double zyx[3] = {j == 0 ? 25.0 * t : 0.0, 0.0, 0.0};
      if (j == spine)
        zyx[0] = 30.0, zyx[1] = 90.0, zyx[2] = 40.0;
      kx_euler_zyx_deg_to_mat3(zyx, want + ((size_t)t * J + j) * 9);
      float *k = kept + ((size_t)t * J + j) * 3;
      for (int c = 0; c < 3; c++) k[c] = (float)zyx[c];
      if (j == 0)
        k[0] = t >= 10 && t < 20 ? (float)(25.0 * t + 720.0) : (float)(25.0 * t + 30.0);
    }
  static const char *const modes[] = {"unwrapped", "continuous", "wrapped"};
  for (int mode = 0; mode < 3; mode++) {
    kx_motion m;
    motion_from_bvh_locals(T, want, 30.0, &m);
    m.extras = calloc(1, sizeof *m.extras);
    assert_non_null(m.extras);
    kx_extra_array *e = &m.extras[0];
    snprintf(e->name, sizeof e->name, "bvh_rotations");
    e->dtype = KX_DT_F4, e->ndim = 3;
    e->shape[0] = (uint64_t)T, e->shape[1] = (uint64_t)J, e->shape[2] = 3;
    e->nbytes = sizeof(float) * 3 * (size_t)T * J;
    e->data = malloc(e->nbytes);
    assert_non_null(e->data);
    memcpy(e->data, kept, e->nbytes);
    m.n_extras = 1;
    kx_option_set o;
    kx_options_init(&o);
    kx_options_set_choice(&o, "bvh_euler", modes[mode], NULL);
    char *text = export_text_opts(&m, &o, NULL);
    bvh_doc d;
    bvh_parse(text, &d);
    const int hips = bvh_find(&d, "Hips"), sp = bvh_find(&d, "Spine1");
    for (int t = 0; t < T; t++) {
      const double *row = d.values + (size_t)t * d.per_frame;
      const int kept_turns = t >= 10 && t < 20;
      const double z = row[d.first_value[hips] + 3],
                   wz = mode < 2 ? 25.0 * t + (t >= 10 ? 720.0 : 0.0)
                                 : (kept_turns ? 25.0 * t + 720.0 : remainder(25.0 * t, 360.0));
      if (fabs(z - wz) > 1e-4)
        fail_msg("%s frame %d: Hips Zrotation %.6f, want %.1f", modes[mode], t, z, wz);
      const double *a = row + d.first_value[sp];
      if (a[0] != 30.0 || a[1] != 90.0 || a[2] != 40.0)
        fail_msg("frame %d: Spine1 %.6f %.6f %.6f, want the kept 30 90 40", t, a[0], a[1], a[2]);
    }
    free(d.values);
    free(text);
    /* of another shape: ignored, the angles computed */
    e->shape[2] = 1, e->shape[1] = (uint64_t)J * 3;
    text = export_text_opts(&m, &o, NULL);
    bvh_parse(text, &d);
    const double *a = d.values + d.first_value[sp];
    assert_true(fabs(a[1] - 90.0) < 1e-3 && !(a[0] == 30.0 && a[2] == 40.0));
    free(d.values);
    free(text);
    kx_motion_free(&m);
  }
  free(want);
  free(kept);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_gimbal_lock_round_trip),
      cmocka_unit_test(test_channels_unwrapped),
      cmocka_unit_test(test_tpose_continuous),
      cmocka_unit_test(test_kept_angles),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
