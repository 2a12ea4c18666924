/* AMASS exporter: keys, dtypes, shapes, z-up conversion, axis-angle round trips. */
#include <stdarg.h>
#include <stddef.h>
#include <setjmp.h>
#include <stdint.h>
#include <cmocka.h>

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "export/formats.h"
#include "import/npz_read.h"
#include "motion/rotation.h"

#define T_FRAMES 8

typedef struct {
  kx_motion m;
  float local[T_FRAMES * 22 * 9];
  float global[T_FRAMES * 22 * 9];
  float posed[T_FRAMES * 22 * 3];
  float root[T_FRAMES * 3];
} fixture;

/* Frame t, joint j: a rotation chosen to cover 0, 180 degrees about x/y/z and generic ones. */
/* The format options the exporters get; reset wherever a test makes its motion. */
static kx_option_set opts;

static void pick_rotation(int t, int j, double aa[3]) {
  static const double special[][3] = {{0, 0, 0},    {M_PI, 0, 0}, {0, M_PI, 0},
                                      {0, 0, M_PI}, {1e-9, 0, 0}, {0, M_PI - 1e-7, 0}};
  const int n_special = (int)(sizeof special / sizeof special[0]);
  if (j < n_special) {
    memcpy(aa, special[(j + t) % n_special], sizeof(double) * 3);
    return;
  }
  aa[0] = 0.3 * sin(0.7 * t + j);
  aa[1] = -0.5 * cos(0.3 * t + 2 * j);
  aa[2] = 0.9 * sin(0.11 * t * j);
}

static fixture *make_fixture(int z_up) {
  fixture *f = calloc(1, sizeof *f);
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SMPLX22);
  for (int t = 0; t < T_FRAMES; t++) {
    for (int j = 0; j < 22; j++) {
      double aa[3], R[9];
      pick_rotation(t, j, aa);
      kx_axis_angle_to_mat3(aa, R);
      kx_mat3_to_f32(R, f->local + (t * 22 + j) * 9);
    }
    f->root[t * 3 + 0] = 0.1f * (float)t;
    f->root[t * 3 + 1] = 0.95f;
    f->root[t * 3 + 2] = -0.2f * (float)t;
  }
  kx_motion_global_from_local(s, T_FRAMES, f->local, f->global);
  kx_motion_fk(s, T_FRAMES, f->global, f->root, f->posed);
  f->m.skel = s;
  f->m.input_skeleton = KX_SKEL_SMPLX22;
  f->m.T = T_FRAMES;
  f->m.J = 22;
  f->m.fps = 20.0;
  f->m.local_rot_mats = f->local;
  f->m.global_rot_mats = f->global;
  f->m.posed_joints = f->posed;
  f->m.root_positions = f->root;
  kx_options_init(&opts);
  kx_options_set_bool(&opts, "amass_z_up", z_up, NULL);
  return f;
}

static void export_and_read(const kx_motion *m, kx_npz *z) {
  kx_mem_sink ms;
  kx_error err = {0};
  kx_mem_sink_init(&ms);
  assert_int_equal(kx_export_amass(m, &opts, &ms.base, &err), 0);
  assert_int_equal(kx_npz_read_mem(ms.data, ms.len, z, &err), 0);
  kx_mem_sink_release(&ms);
}

static const kx_npz_array *need(const kx_npz *z, const char *name, const char *descr, int ndim,
                                uint64_t d0, uint64_t d1) {
  const kx_npz_array *a = kx_npz_get(z, name);
  assert_non_null(a);
  assert_string_equal(a->descr, descr);
  assert_int_equal(a->ndim, ndim);
  if (ndim > 0)
    assert_int_equal(a->shape[0], d0);
  if (ndim > 1)
    assert_int_equal(a->shape[1], d1);
  return a;
}

static void test_keys_dtypes_shapes(void **state) {
  (void)state;
  fixture *f = make_fixture(1);
  kx_npz z;
  export_and_read(&f->m, &z);
  static const char *order[] = {"trans",     "root_orient",        "pose_body",
                                "gender",    "surface_model_type", "betas",
                                "num_betas", "mocap_frame_rate",   "pose_jaw",
                                "pose_eye",  "pose_hand",          "mocap_time_length"};
  assert_int_equal(z.n, 12);
  for (int i = 0; i < 12; i++) assert_string_equal(z.arrays[i].name, order[i]);
  need(&z, "trans", "<f4", 2, T_FRAMES, 3);
  need(&z, "root_orient", "<f4", 2, T_FRAMES, 3);
  need(&z, "pose_body", "<f4", 2, T_FRAMES, 63);
  const kx_npz_array *g = need(&z, "gender", "<U7", 0, 0, 0);
  const kx_npz_array *st = need(&z, "surface_model_type", "<U5", 0, 0, 0);
  const uint32_t neutral[7] = {'n', 'e', 'u', 't', 'r', 'a', 'l'};
  const uint32_t smplx[5] = {'s', 'm', 'p', 'l', 'x'};
  assert_memory_equal(g->data, neutral, sizeof neutral);
  assert_memory_equal(st->data, smplx, sizeof smplx);
  const kx_npz_array *b = need(&z, "betas", "<f4", 1, 16, 0);
  assert_memory_equal(b->data, kx_skeleton_get(KX_SKEL_SMPLX22)->betas16, 16 * sizeof(float));
  int64_t nb;
  memcpy(&nb, need(&z, "num_betas", "<i8", 0, 0, 0)->data, 8);
  assert_int_equal(nb, 16);
  double fr, tl;
  memcpy(&fr, need(&z, "mocap_frame_rate", "<f8", 0, 0, 0)->data, 8);
  memcpy(&tl, need(&z, "mocap_time_length", "<f8", 0, 0, 0)->data, 8);
  assert_true(fr == 20.0);
  assert_true(fabs(tl - T_FRAMES / 20.0) < 1e-12);
  const kx_npz_array *jaw = need(&z, "pose_jaw", "<f8", 2, T_FRAMES, 3);
  const kx_npz_array *eye = need(&z, "pose_eye", "<f8", 2, T_FRAMES, 6);
  for (size_t i = 0; i < jaw->nbytes / 8; i++) assert_true(((double *)jaw->data)[i] == 0.0);
  for (size_t i = 0; i < eye->nbytes / 8; i++) assert_true(((double *)eye->data)[i] == 0.0);
  const kx_npz_array *hand = need(&z, "pose_hand", "<f8", 2, T_FRAMES, 90);
  for (int t = 0; t < T_FRAMES; t++)
    assert_memory_equal((double *)hand->data + t * 90,
                        kx_skeleton_get(KX_SKEL_SMPLX22)->mean_hands_axis_angle_90,
                        90 * sizeof(double));
  kx_npz_free(&z);
  free(f);
}

/* Every body joint's axis-angle rebuilds its local rotation; 0 degrees is exactly zero and
 * 180 degrees about each axis has norm pi. */
static void test_axis_angle_round_trip(void **state) {
  (void)state;
  fixture *f = make_fixture(1);
  kx_npz z;
  export_and_read(&f->m, &z);
  const float *pb = kx_npz_get(&z, "pose_body")->data;
  int saw_zero = 0, saw_pi = 0;
  for (int t = 0; t < T_FRAMES; t++)
    for (int j = 1; j < 22; j++) {
      const float *v = pb + (t * 21 + (j - 1)) * 3;
      double aa[3] = {v[0], v[1], v[2]}, R[9], src[9];
      double n = sqrt(aa[0] * aa[0] + aa[1] * aa[1] + aa[2] * aa[2]);
      kx_axis_angle_to_mat3(aa, R);
      kx_mat3_from_f32(f->local + (t * 22 + j) * 9, src);
      assert_true(kx_mat3_angle_between(R, src) < 1e-5);
      double want[3];
      pick_rotation(t, j, want);
      double wn = sqrt(want[0] * want[0] + want[1] * want[1] + want[2] * want[2]);
      if (wn == 0.0) {
        assert_true(n == 0.0);
        saw_zero++;
      }
      if (wn == M_PI) {
        assert_true(fabs(n - M_PI) < 1e-6);
        saw_pi++;
      }
    }
  assert_true(saw_zero > 0);
  assert_true(saw_pi >= 3);
  kx_npz_free(&z);
  free(f);
}

/* trans = A root - pelvis_rest and root_orient = aa(A L_root), A the z-up matrix. */
static void test_z_up_and_trans(void **state) {
  (void)state;
  static const double A[9] = {-1, 0, 0, 0, 0, 1, 0, 1, 0};
  for (int z_up = 0; z_up <= 1; z_up++) {
    fixture *f = make_fixture(z_up);
    kx_npz z;
    export_and_read(&f->m, &z);
    const float *tr = kx_npz_get(&z, "trans")->data;
    const float *ro = kx_npz_get(&z, "root_orient")->data;
    const double *pelvis = kx_skeleton_get(KX_SKEL_SMPLX22)->neutral_joints[0];
    for (int t = 0; t < T_FRAMES; t++) {
      double r[3] = {f->root[t * 3], f->root[t * 3 + 1], f->root[t * 3 + 2]}, w[3];
      if (z_up)
        kx_mat3_vec(A, r, w);
      else
        memcpy(w, r, sizeof w);
      for (int k = 0; k < 3; k++) assert_true(fabs(tr[t * 3 + k] - (w[k] - pelvis[k])) < 1e-6);
      double aa[3] = {ro[t * 3], ro[t * 3 + 1], ro[t * 3 + 2]}, R[9], L[9], AL[9];
      kx_axis_angle_to_mat3(aa, R);
      kx_mat3_from_f32(f->local + t * 22 * 9, L);
      if (z_up)
        kx_mat3_mul(A, L, AL);
      else
        memcpy(AL, L, sizeof AL);
      assert_true(kx_mat3_angle_between(R, AL) < 1e-5);
    }
    kx_npz_free(&z);
    free(f);
  }
}

static void test_betas_override(void **state) {
  (void)state;
  fixture *f = make_fixture(1);
  float betas[10] = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10};
  double betas_d[10];
  for (int i = 0; i < 10; i++) betas_d[i] = betas[i];
  assert_int_equal(kx_options_set_floats(&opts, "betas", betas_d, 10, NULL), 0);
  kx_npz z;
  export_and_read(&f->m, &z);
  const kx_npz_array *b = need(&z, "betas", "<f4", 1, 10, 0);
  assert_memory_equal(b->data, betas, sizeof betas);
  int64_t nb;
  memcpy(&nb, kx_npz_get(&z, "num_betas")->data, 8);
  assert_int_equal(nb, 10);
  kx_npz_free(&z);
  free(f);
}

static void test_refuses_other_skeletons(void **state) {
  (void)state;
  fixture *f = make_fixture(1);
  f->m.skel = kx_skeleton_get(KX_SKEL_G1SKEL34);
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  kx_error err = {0};
  assert_int_equal(kx_export_amass(&f->m, &opts, &ms.base, &err), -1);
  assert_int_equal(err.code, KX_E_UNSUPPORTED_FORMAT);
  assert_non_null(strstr(err.message, "amass"));
  assert_int_equal(ms.len, 0);
  kx_mem_sink_release(&ms);
  free(f);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_keys_dtypes_shapes),      cmocka_unit_test(test_axis_angle_round_trip),
      cmocka_unit_test(test_z_up_and_trans),          cmocka_unit_test(test_betas_override),
      cmocka_unit_test(test_refuses_other_skeletons),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
