/* Tracker NPZ exporter (export/tracker.c): members, order, dtypes and shapes as mjlab's
 * csv_to_npz.py saves them, read back by our own NPZ reader (numpy reads them in
 * tests/integration/test_tracker.py, MuJoCo checks the values in
 * tests/interop/mujoco_tracker.c); joint_pos equals the CSV exporter's hinges where the
 * grid meets a source frame; the rate option and its bounds; other skeletons refused. */
#include <float.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "export/formats.h"
#include "export/qpos_csv.h"
#include "import/npz_read.h"
#include "motion/g1_hinge.h"
#include "motion/motion.h"
#include "motion/rotation.h"
#include "motion/skeleton.h"

static kx_option_set opts;

/* T frames of the G1 at rest but for a turning root and one bending knee. */
static void motion_make(kx_motion *m, kx_skel_id id, int T, double fps) {
  const kx_skeleton *s = kx_skeleton_get(id);
  memset(m, 0, sizeof *m);
  m->skel = s;
  m->input_skeleton = id;
  m->T = T;
  m->J = s->num_joints;
  m->fps = fps;
  const size_t n = (size_t)T * m->J;
  m->local_rot_mats = calloc(n * 9, sizeof(float));
  m->global_rot_mats = calloc(n * 9, sizeof(float));
  m->posed_joints = calloc(n * 3, sizeof(float));
  m->root_positions = calloc((size_t)T * 3, sizeof(float));
  const int knee = kx_skeleton_joint(s, "left_knee_skel");
  for (int t = 0; t < T; t++) {
    for (int j = 0; j < m->J; j++) {
      double aa[3] = {0, 0, 0}, R[9];
      if (j == 0)
        aa[1] = 0.02 * t; /* about Kimodo's y (up) */
      if (j == knee)
        aa[0] = 0.03 * t;
      kx_axis_angle_to_mat3(aa, R);
      kx_mat3_to_f32(R, m->local_rot_mats + ((size_t)t * m->J + j) * 9);
    }
    m->root_positions[t * 3 + 2] = (float)(0.01 * t);
  }
  kx_motion_global_from_local(s, T, m->local_rot_mats, m->global_rot_mats);
}

static void motion_drop(kx_motion *m) {
  free(m->local_rot_mats);
  free(m->global_rot_mats);
  free(m->posed_joints);
  free(m->root_positions);
}

static int export_npz(const kx_motion *m, kx_npz *z, kx_error *err) {
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  int rc = kx_export_tracker(m, &opts, &ms.base, err);
  if (rc == 0 && kx_npz_read_mem(ms.data, ms.len, z, err) != 0)
    fail_msg("read back: %s", err->message);
  kx_mem_sink_release(&ms);
  return rc;
}

static void test_members(void **state) {
  (void)state;
  kx_motion m;
  motion_make(&m, KX_SKEL_G1SKEL34, 31, 30);
  kx_options_init(&opts);
  kx_npz z;
  kx_error err;
  assert_int_equal(export_npz(&m, &z, &err), 0);
  static const char *const keys[] = {
      "fps",         "joint_pos",      "joint_vel",      "body_pos_w",
      "body_quat_w", "body_lin_vel_w", "body_ang_vel_w", "joint_names",
      "body_names"};
  assert_int_equal(z.n, 9);
  for (int i = 0; i < 9; i++) assert_string_equal(z.arrays[i].name, keys[i]);
  assert_string_equal(z.arrays[0].descr, "<f8");
  assert_true(z.arrays[0].ndim == 1 && z.arrays[0].shape[0] == 1);
  assert_true(*(const double *)z.arrays[0].data == 50.0);
  const uint64_t T = 50; /* len(arange(0, 30/30, 1/50)) */
  for (int i = 1; i < 7; i++) {
    assert_string_equal(z.arrays[i].descr, "<f4");
    assert_true(z.arrays[i].shape[0] == T);
  }
  assert_true(z.arrays[1].ndim == 2 && z.arrays[1].shape[1] == 29);
  assert_true(z.arrays[4].ndim == 3 && z.arrays[4].shape[1] == 30 && z.arrays[4].shape[2] == 4);
  assert_string_equal(z.arrays[7].descr, "<U26");
  assert_string_equal(z.arrays[8].descr, "<U25");
  const uint32_t *bn = z.arrays[8].data, *jn = z.arrays[7].data;
  assert_true(bn[0] == 'p' && bn[5] == 's' && bn[6] == 0); /* "pelvis", zero padded */
  assert_true(jn[26 * 28] == 'r');                         /* right_wrist_yaw_joint */
  /* output frame 5 is source frame 3 exactly: the CSV's hinge (float32) */
  const kx_g1_frames *g1 = kx_g1_frames_get();
  double row[KX_QPOS_COLUMNS];
  kx_qpos_row(&m, 3, g1, KX_G1_RULE_KIMODO, row);
  const float *jp = z.arrays[1].data;
  for (int j = 0; j < 29; j++) assert_true(fabsf(jp[5 * 29 + j] - (float)row[7 + j]) < 1e-6f);
  assert_true(fabsf(jp[5 * 29 + 3] - jp[3]) > 0.05f); /* the knee bends (0.09 rad turned) */
  /* the pelvis is the root: position and the steady world angular velocity (0.6 rad/s about z) */
  const float *bp = z.arrays[3].data, *ba = z.arrays[6].data;
  assert_true(fabsf(bp[5 * 90 + 0] - 0.03f) < 1e-6f);
  assert_true(fabsf(ba[5 * 90 + 2] - 0.6f) < 1e-4f);
  kx_npz_free(&z);
  /* the rate option */
  assert_int_equal(kx_options_set_rate(&opts, "tracker_fps", 30, &err), 0);
  assert_int_equal(export_npz(&m, &z, &err), 0);
  assert_true(z.arrays[1].shape[0] == 30 && *(const double *)z.arrays[0].data == 30.0);
  kx_npz_free(&z);
  assert_int_equal(kx_options_set_rate(&opts, "tracker_fps", 241, &err), 0);
  assert_int_equal(export_npz(&m, &z, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  assert_string_equal(err.message, "tracker_fps: 241 Hz is more than 8 times the motion's 30 Hz");
  motion_drop(&m);
}

static void test_one_frame(void **state) {
  (void)state;
  kx_motion m;
  motion_make(&m, KX_SKEL_G1SKEL34, 1, 30);
  kx_options_init(&opts);
  kx_npz z;
  kx_error err;
  assert_int_equal(export_npz(&m, &z, &err), 0);
  assert_true(z.arrays[1].shape[0] == 1);
  const float *v = z.arrays[5].data;
  for (int k = 0; k < 90; k++) assert_true(v[k] == 0.0f);
  kx_npz_free(&z);
  motion_drop(&m);
}

/* Roots jumping between ±3.4e38 m (finite float32, so valid): the velocities would
 * overflow float32; every member stays finite. */
static void test_huge_root_stays_finite(void **state) {
  (void)state;
  kx_motion m;
  motion_make(&m, KX_SKEL_G1SKEL34, 4, 1000);
  for (int t = 0; t < 4; t++) m.root_positions[t * 3] = t % 2 ? 3.4e38f : -3.4e38f;
  kx_options_init(&opts);
  kx_npz z;
  kx_error err;
  assert_int_equal(kx_options_set_rate(&opts, "tracker_fps", 1000, &err), 0); /* 3 frames */
  assert_int_equal(export_npz(&m, &z, &err), 0);
  for (int i = 1; i < 7; i++) {
    const float *v = z.arrays[i].data;
    for (size_t k = 0; k < z.arrays[i].nbytes / 4; k++) assert_true(isfinite(v[k]));
  }
  const float *lin = z.arrays[5].data;
  assert_true(z.arrays[5].shape[0] == 3);
  assert_true(fabsf(lin[1]) == FLT_MAX); /* Kimodo x is MuJoCo y; saturated */
  kx_npz_free(&z);
  motion_drop(&m);
}

static void test_other_skeleton_refused(void **state) {
  (void)state;
  kx_motion m;
  motion_make(&m, KX_SKEL_SMPLX22, 3, 30);
  kx_options_init(&opts);
  kx_npz z;
  kx_error err;
  assert_int_equal(export_npz(&m, &z, &err), -1);
  assert_int_equal(err.code, KX_E_UNSUPPORTED_FORMAT);
  assert_non_null(strstr(err.message, "tracker"));
  motion_drop(&m);
  const kx_format_desc *d = kx_format_find("tracker");
  assert_non_null(d);
  assert_true(d->skeletons == KX_SKEL_BIT(KX_SKEL_G1SKEL34) && d->defaults == 0);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_members),
      cmocka_unit_test(test_one_frame),
      cmocka_unit_test(test_huge_root_stays_finite),
      cmocka_unit_test(test_other_skeleton_refused),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
