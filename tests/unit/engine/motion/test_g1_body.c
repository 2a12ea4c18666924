/* G1 bodies (g1_body.h): the table agrees with the skeleton's hinge table (names, axes,
 * body quaternions: the two were copied from the MJCF separately); the rest pose chains
 * the <body pos> offsets; a moved root moves every body rigidly; and the velocities are
 * the time derivative of the poses (central differences of kx_g1_forward along qvel). */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "motion/g1_body.h"
#include "motion/g1_hinge.h"
#include "motion/rotation.h"
#include "motion/skeleton.h"

static void table_matches_skeleton(void **state) {
  (void)state;
  const kx_g1_body *b = kx_g1_body_table();
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  assert_int_equal(s->num_hinges, KX_G1_BODIES - 1);
  assert_string_equal(b[0].name, "pelvis");
  assert_int_equal(b[0].parent, -1);
  for (int i = 1; i < KX_G1_BODIES; i++) {
    const kx_g1_hinge *h = &s->hinges[i - 1];
    assert_true(b[i].parent >= 0 && b[i].parent < i); /* depth-first: parents come first */
    assert_string_equal(b[i].name, h->mujoco_body);
    assert_string_equal(b[i].joint, h->mujoco_joint);
    for (int k = 0; k < 3; k++) assert_true(h->axis_mujoco[k] == (k == b[i].axis ? 1.0 : 0.0));
    double n = 0;
    for (int k = 0; k < 4; k++) n += h->body_quat_wxyz[k] * h->body_quat_wxyz[k];
    for (int k = 0; k < 4; k++)
      assert_true(fabs(b[i].quat[k] - h->body_quat_wxyz[k] / sqrt(n)) < 1e-12);
  }
}

static void rest_pose_chains_offsets(void **state) {
  (void)state;
  double q[KX_G1_QPOS] = {0.1, -0.2, 0.793, 1, 0, 0, 0};
  kx_g1_pose p;
  kx_g1_forward(q, &p);
  /* left_hip_pitch_link: pelvis + its pos; waist_yaw_link and torso_link: no offset */
  assert_true(fabs(p.pos[1][1] - (-0.2 + 0.064452)) < 1e-15);
  assert_true(fabs(p.pos[1][2] - (0.793 - 0.1027)) < 1e-15);
  assert_true(fabs(p.pos[13][0] - 0.1) < 1e-15 && fabs(p.pos[13][2] - 0.793) < 1e-15);
  for (int k = 0; k < 3; k++) assert_true(fabs(p.pos[15][k] - p.pos[14][k]) < 1e-15);
  /* a body without a quat and at angle 0 keeps its parent's orientation */
  for (int k = 0; k < 4; k++) assert_true(fabs(p.quat[3][k] - p.quat[2][k]) < 1e-15);
  /* the hip roll body is turned by its <body quat> */
  assert_true(fabs(p.quat[2][2] - kx_g1_body_table()[2].quat[2]) < 1e-15);
}

static void fill_pose(double q[KX_G1_QPOS], unsigned seed) {
  for (int i = 0; i < KX_G1_QPOS; i++) {
    seed = seed * 1103515245u + 12345u;
    q[i] = ((double)(seed >> 8) / (double)(1u << 24) - 0.5) * 2.0; /* [-1, 1) */
  }
  double n = 0;
  for (int k = 3; k < 7; k++) n += q[k] * q[k];
  for (int k = 3; k < 7; k++) q[k] /= sqrt(n);
}

static void root_moves_bodies_rigidly(void **state) {
  (void)state;
  double q[KX_G1_QPOS], q0[KX_G1_QPOS];
  fill_pose(q, 7);
  memcpy(q0, q, sizeof q);
  q0[0] = q0[1] = q0[2] = 0;
  q0[3] = 1, q0[4] = q0[5] = q0[6] = 0;
  kx_g1_pose p, p0;
  kx_g1_forward(q, &p);
  kx_g1_forward(q0, &p0);
  double R[9];
  kx_quat_to_mat3(q + 3, R);
  for (int b = 0; b < KX_G1_BODIES; b++) {
    double x[3], G[9];
    kx_mat3_vec(R, p0.pos[b], x);
    for (int k = 0; k < 3; k++) assert_true(fabs(p.pos[b][k] - (x[k] + q[k])) < 1e-12);
    kx_mat3_mul(R, p0.rot[b], G);
    for (int k = 0; k < 9; k++) assert_true(fabs(p.rot[b][k] - G[k]) < 1e-12);
  }
}

/* qpos moved by qvel over h: the root turned by its world angular velocity */
static void step(const double q[KX_G1_QPOS], const double v[KX_G1_QVEL], double h,
                 double out[KX_G1_QPOS]) {
  memcpy(out, q, KX_G1_QPOS * sizeof(double));
  for (int k = 0; k < 3; k++) out[k] += h * v[k];
  for (int j = 0; j < 29; j++) out[7 + j] += h * v[6 + j];
  const double aa[3] = {h * v[3], h * v[4], h * v[5]};
  double W[9], R[9], RW[9];
  kx_axis_angle_to_mat3(aa, W);
  kx_quat_to_mat3(q + 3, R);
  kx_mat3_mul(W, R, RW);
  kx_mat3_to_quat(RW, out + 3);
}

static void velocity_is_the_derivative(void **state) {
  (void)state;
  const double h = 1e-6;
  for (unsigned seed = 1; seed < 6; seed++) {
    double q[KX_G1_QPOS], v[KX_G1_QPOS], qa[KX_G1_QPOS], qb[KX_G1_QPOS];
    fill_pose(q, seed);
    fill_pose(v, seed * 31); /* any numbers will do; the first 35 are the rates */
    step(q, v, -h, qa);
    step(q, v, h, qb);
    kx_g1_pose p, pa, pb;
    double lin[KX_G1_BODIES][3], ang[KX_G1_BODIES][3];
    kx_g1_forward(q, &p);
    kx_g1_forward(qa, &pa);
    kx_g1_forward(qb, &pb);
    kx_g1_velocity(&p, v, lin, ang);
    for (int b = 0; b < KX_G1_BODIES; b++) {
      double dR[9], W[9];
      for (int k = 0; k < 9; k++) dR[k] = (pb.rot[b][k] - pa.rot[b][k]) / (2 * h);
      kx_mat3_mul_nt(dR, p.rot[b], W); /* dR·Rᵀ = [w]× */
      const double w[3] = {W[7], W[2], W[3]};
      for (int k = 0; k < 3; k++) {
        const double dx = (pb.pos[b][k] - pa.pos[b][k]) / (2 * h);
        if (fabs(dx - lin[b][k]) > 1e-6 || fabs(w[k] - ang[b][k]) > 1e-6)
          fail_msg("body %d axis %d: lin %g vs %g, ang %g vs %g", b, k, lin[b][k], dx, ang[b][k],
                   w[k]);
      }
    }
  }
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(table_matches_skeleton),
      cmocka_unit_test(rest_pose_chains_offsets),
      cmocka_unit_test(root_moves_bodies_rigidly),
      cmocka_unit_test(velocity_is_the_derivative),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
