/* Skeleton tables: the generated C tables agree with the skeleton JSON files value for
 * value, and hold the invariants the hierarchy code relies on. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cJSON.h>
#include <cmocka.h>

#include "import/npz_read.h"
#include "motion/rotation.h"
#include "motion/skeleton.h"
#include "testutil.h"

static cJSON *load_json(const char *name) {
  char path[1024];
  snprintf(path, sizeof path, "%s/skeletons/%s.json", kx_test_data_dir(), name);
  size_t n;
  char *buf = kx_test_slurp(path, &n);
  cJSON *j = cJSON_Parse(buf);
  free(buf);
  assert_non_null(j);
  return j;
}

static double num(const cJSON *arr, int i) {
  const cJSON *x = cJSON_GetArrayItem(arr, i);
  assert_non_null(x);
  assert_true(cJSON_IsNumber(x));
  return x->valuedouble;
}

/* m: JSON [N][3][3]; t: C [N][9] float */
static void check_mats_f32(const cJSON *m, const float (*t)[9], int n) {
  assert_non_null(m);
  assert_int_equal(cJSON_GetArraySize(m), n);
  for (int j = 0; j < n; j++) {
    const cJSON *mj = cJSON_GetArrayItem(m, j);
    for (int r = 0; r < 3; r++)
      for (int c = 0; c < 3; c++)
        assert_true((float)num(cJSON_GetArrayItem(mj, r), c) == t[j][r * 3 + c]);
  }
}

static void check_vec3(const cJSON *v, const double (*t)[3], int n) {
  assert_non_null(v);
  assert_int_equal(cJSON_GetArraySize(v), n);
  for (int j = 0; j < n; j++)
    for (int c = 0; c < 3; c++) assert_true(num(cJSON_GetArrayItem(v, j), c) == t[j][c]);
}

static void check_common(kx_skel_id id, const char *name, int nj) {
  const kx_skeleton *s = kx_skeleton_get(id);
  assert_non_null(s);
  assert_int_equal(s->id, id);
  assert_string_equal(s->name, name);
  assert_int_equal(s->num_joints, nj);
  cJSON *j = load_json(name);
  const cJSON *names = cJSON_GetObjectItem(j, "joint_names");
  const cJSON *parents = cJSON_GetObjectItem(j, "parents");
  assert_int_equal(cJSON_GetArraySize(names), nj);
  assert_int_equal(s->parents[0], -1);
  for (int i = 0; i < nj; i++) {
    assert_string_equal(s->joint_names[i], cJSON_GetArrayItem(names, i)->valuestring);
    assert_int_equal(s->parents[i], (int)num(parents, i));
    if (i > 0) {
      assert_true(s->parents[i] >= 0);
      assert_true(s->parents[i] < i); /* hierarchy helpers walk joints in index order */
    }
    assert_int_equal(kx_skeleton_joint(s, s->joint_names[i]), i);
  }
  check_vec3(cJSON_GetObjectItem(j, "neutral_joints_m"), s->neutral_joints, nj);
  cJSON_Delete(j);
}

static void test_get_and_lookup(void **state) {
  (void)state;
  assert_null(kx_skeleton_get(KX_SKEL_COUNT));
  assert_null(kx_skeleton_get((kx_skel_id)-1));
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SOMA30);
  assert_int_equal(kx_skeleton_joint(s, "Hips"), 0);
  assert_int_equal(kx_skeleton_joint(s, "LeftArm"), 11);
  assert_int_equal(kx_skeleton_joint(s, "NoSuchJoint"), -1);
  assert_int_equal(kx_skeleton_joint(s, ""), -1);
  assert_int_equal(kx_skeleton_joint(NULL, "Hips"), -1);
  assert_int_equal(kx_skeleton_joint(s, NULL), -1);
}

static void test_somaskel30(void **state) {
  (void)state;
  check_common(KX_SKEL_SOMA30, "somaskel30", 30);
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SOMA30);
  const kx_skeleton *s77 = kx_skeleton_get(KX_SKEL_SOMA77);
  /* spot checks read off the JSON */
  assert_string_equal(s->joint_names[13], "LeftHand");
  assert_int_equal(s->parents[13], 12);
  assert_int_equal(s->parents[22], 0); /* LeftLeg hangs off Hips */
  assert_true(s->neutral_joints[1][1] == 0.050037625614476805);
  assert_non_null(s->index_in_somaskel77);
  assert_null(s->relaxed_hands_local);
  assert_null(s->hinges);
  cJSON *j = load_json("somaskel30");
  const cJSON *idx = cJSON_GetObjectItem(j, "index_in_somaskel77");
  int seen[77] = {0};
  for (int i = 0; i < 30; i++) {
    int k = s->index_in_somaskel77[i];
    assert_int_equal(k, (int)num(idx, i));
    assert_true(k >= 0 && k < 77);
    assert_string_equal(s77->joint_names[k], s->joint_names[i]);
    assert_int_equal(seen[k], 0);
    seen[k] = 1;
    /* the 30-joint parent of i is an ancestor in 77 of i's slot */
    if (i > 0) {
      int target = s->index_in_somaskel77[s->parents[i]];
      int a = s77->parents[k];
      while (a >= 0 && a != target) a = s77->parents[a];
      assert_int_equal(a, target);
    }
  }
  cJSON_Delete(j);
}

static void test_somaskel77(void **state) {
  (void)state;
  check_common(KX_SKEL_SOMA77, "somaskel77", 77);
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SOMA77);
  assert_string_equal(s->joint_names[0], "Hips");
  assert_int_equal(kx_skeleton_joint(s, "LeftHandThumb1"), 15);
  assert_null(s->index_in_somaskel77);
  cJSON *j = load_json("somaskel77");
  check_vec3(cJSON_GetObjectItem(j, "bvh_neutral_joints_m"), s->bvh_neutral_joints, 77);
  check_mats_f32(cJSON_GetObjectItem(j, "standard_t_pose_global_offsets_rots"),
                 s->t_pose_global_offsets, 77);
  check_mats_f32(cJSON_GetObjectItem(j, "relaxed_hands_rest_pose_local_rots"),
                 s->relaxed_hands_local, 77);
  assert_true(s->t_pose_global_offsets[0][1] == 0.0f && s->t_pose_global_offsets[0][2] == 1.0f);
  assert_true(s->t_pose_global_offsets[0][3] == 0.9999945759773254f);
  cJSON_Delete(j);
  /* the rotation tables are rotations */
  for (int i = 0; i < 77; i++) {
    double m[9], eo, ed;
    kx_mat3_from_f32(s->relaxed_hands_local[i], m);
    kx_mat3_rotation_error(m, &eo, &ed);
    assert_true(eo < 1e-5 && ed < 1e-5);
    kx_mat3_from_f32(s->t_pose_global_offsets[i], m);
    kx_mat3_rotation_error(m, &eo, &ed);
    assert_true(eo < 1e-5 && ed < 1e-5);
  }
}

static void test_g1skel34(void **state) {
  (void)state;
  check_common(KX_SKEL_G1SKEL34, "g1skel34", 34);
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  assert_string_equal(s->joint_names[0], "pelvis_skel");
  assert_string_equal(s->joint_names[1], "left_hip_pitch_skel");
  assert_true(s->neutral_joints[1][1] == -0.10270000000000001);
  assert_int_equal(s->num_hinges, 29);
  cJSON *j = load_json("g1skel34");
  check_mats_f32(cJSON_GetObjectItem(j, "rest_pose_local_rots"), s->rest_pose_local_rots, 34);
  const cJSON *hs = cJSON_GetObjectItem(j, "mujoco_hinges");
  assert_int_equal(cJSON_GetArraySize(hs), 29);
  for (int i = 0; i < 29; i++) {
    const cJSON *h = cJSON_GetArrayItem(hs, i);
    const kx_g1_hinge *g = &s->hinges[i];
    assert_string_equal(g->mujoco_joint, cJSON_GetObjectItem(h, "mujoco_joint")->valuestring);
    assert_string_equal(g->mujoco_body, cJSON_GetObjectItem(h, "mujoco_body")->valuestring);
    assert_string_equal(g->kimodo_joint, cJSON_GetObjectItem(h, "kimodo_joint")->valuestring);
    assert_int_equal(g->kimodo_index, cJSON_GetObjectItem(h, "kimodo_index")->valueint);
    assert_int_equal(kx_skeleton_joint(s, g->kimodo_joint), g->kimodo_index);
    for (int c = 0; c < 3; c++)
      assert_true(g->axis_mujoco[c] == num(cJSON_GetObjectItem(h, "axis_mujoco"), c));
    for (int c = 0; c < 4; c++)
      assert_true(g->body_quat_wxyz[c] == num(cJSON_GetObjectItem(h, "body_quat_wxyz"), c));
    for (int c = 0; c < 2; c++)
      assert_true(g->range_rad[c] == num(cJSON_GetObjectItem(h, "range_rad"), c));
  }
  assert_string_equal(s->hinges[3].mujoco_joint, "left_knee_joint");
  assert_true(s->hinges[3].body_quat_wxyz[2] == 0.0873386);
  check_vec3(cJSON_GetObjectItem(j, "kimodo_to_mujoco_matrix"), s->kimodo_to_mujoco, 3);
  /* MuJoCo x = Kimodo z, y = x, z = y */
  assert_true(s->kimodo_to_mujoco[0][2] == 1.0 && s->kimodo_to_mujoco[1][0] == 1.0 &&
              s->kimodo_to_mujoco[2][1] == 1.0);
  cJSON_Delete(j);
}

static void test_smplx22(void **state) {
  (void)state;
  check_common(KX_SKEL_SMPLX22, "smplx22", 22);
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SMPLX22);
  assert_string_equal(s->joint_names[0], "pelvis");
  assert_string_equal(s->joint_names[21], "right_wrist");
  cJSON *j = load_json("smplx22");
  const cJSON *b = cJSON_GetObjectItem(j, "betas_16");
  for (int i = 0; i < 16; i++) assert_true(s->betas16[i] == (float)num(b, i));
  assert_true(s->betas16[0] == 1.1589494943618774f);
  const cJSON *mh = cJSON_GetObjectItem(j, "mean_hands_axis_angle_90");
  for (int i = 0; i < 90; i++) assert_true(s->mean_hands_axis_angle_90[i] == num(mh, i));
  assert_true(s->mean_hands_axis_angle_90[1] == 0.04289217484104639);
  assert_null(s->hinges);
  assert_null(s->relaxed_hands_local);
  cJSON_Delete(j);
}

/* The C tables anchored outside themselves: FK of the rest joints with each Kimodo example's
 * global rotations, p[j] = p[parent] + G[parent]·(n[j] − n[parent]), gives the example's
 * posed_joints (written by Kimodo's model) within 0.01 mm
 * (test_skeleton_fk.py does the same from the JSON, in numpy). Measured <= 0.0006 mm. */
static void test_fk_matches_kimodo_examples(void **state) {
  (void)state;
  static const struct {
    const char *name;
    kx_skel_id id;
  } ex[] = {{"g1-01_single_text_prompt", KX_SKEL_G1SKEL34},
            {"g1-03_full_body_keyframes", KX_SKEL_G1SKEL34},
            {"g1-05_root_path", KX_SKEL_G1SKEL34},
            {"g1-07_text_terrain", KX_SKEL_G1SKEL34},
            {"soma-01_single_text_prompt", KX_SKEL_SOMA30},
            {"soma-03_full_body_keyframes", KX_SKEL_SOMA30},
            {"soma-05_root_path", KX_SKEL_SOMA30},
            {"soma-07_mixed_constraints", KX_SKEL_SOMA30}};
  for (size_t e = 0; e < sizeof ex / sizeof ex[0]; e++) {
    const kx_skeleton *s = kx_skeleton_get(ex[e].id);
    char path[512];
    snprintf(path, sizeof path, "%s/examples/%s/motion.npz", kx_test_data_dir(), ex[e].name);
    kx_npz z;
    kx_error err;
    if (kx_npz_read_file(path, &z, &err) != 0)
      fail_msg("%s: %s", path, err.message);
    const kx_npz_array *pj = kx_npz_get(&z, "posed_joints");
    const kx_npz_array *gr = kx_npz_get(&z, "global_rot_mats");
    assert_non_null(pj);
    assert_non_null(gr);
    assert_string_equal(pj->descr, "<f4");
    assert_string_equal(gr->descr, "<f4");
    int J = s->num_joints;
    assert_int_equal(pj->shape[1], J);
    assert_int_equal(gr->shape[1], J);
    size_t T = pj->shape[0];
    const float *P = pj->data, *Gf = gr->data;
    double worst = 0;
    double(*p)[3] = malloc((size_t)J * sizeof *p);
    assert_non_null(p);
    for (size_t t = 0; t < T; t++) {
      for (int j = 0; j < J; j++) {
        const float *want = P + (t * (size_t)J + (size_t)j) * 3;
        int k = s->parents[j];
        if (k < 0) {
          for (int c = 0; c < 3; c++) p[j][c] = want[c];
          continue;
        }
        assert_true(k < j);
        double G[9], d[3], o[3];
        kx_mat3_from_f32(Gf + (t * (size_t)J + (size_t)k) * 9, G);
        for (int c = 0; c < 3; c++) d[c] = s->neutral_joints[j][c] - s->neutral_joints[k][c];
        kx_mat3_vec(G, d, o);
        double e2 = 0;
        for (int c = 0; c < 3; c++) {
          p[j][c] = p[k][c] + o[c];
          e2 += (p[j][c] - want[c]) * (p[j][c] - want[c]);
        }
        worst = fmax(worst, 1000.0 * sqrt(e2));
      }
    }
    print_message("%s (%s): FK max %.5f mm off posed_joints\n", ex[e].name, s->name, worst);
    if (worst > 0.01)
      fail_msg("%s: FK of %s's rest joints is %.5f mm off posed_joints (<= 0.01)", ex[e].name,
               s->name, worst);
    free(p);
    kx_npz_free(&z);
  }
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_get_and_lookup), cmocka_unit_test(test_somaskel30),
      cmocka_unit_test(test_somaskel77),     cmocka_unit_test(test_g1skel34),
      cmocka_unit_test(test_smplx22),        cmocka_unit_test(test_fk_matches_kimodo_examples),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
