/* AMASS-style SMPL-X NPZ: axis-angle pose, z-up (by default), AMASS key set and dtypes. */
#include <stdlib.h>
#include <string.h>

#include "export/formats.h"
#include "export/npz_writer.h"
#include "motion/rotation.h"

/* Kimodo (y-up, +z forward) to AMASS (z-up, +y forward). */
static const double kx_amass_z_up[9] = {-1, 0, 0, 0, 0, 1, 0, 1, 0};

#define KX_AMASS_BODY_JOINTS 21

/* A 0-d numpy unicode string: UTF-32LE, `n` code units, zero padded. */
static void kx_amass_utf32(const char *s, uint32_t *out, int n) {
  for (int i = 0; i < n; i++) out[i] = (uint32_t)(unsigned char)(*s ? *s++ : 0);
}

int kx_export_amass(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err) {
  const kx_skeleton *s = m->skel;
  if (s->id != KX_SKEL_SMPLX22 || m->J != s->num_joints || s->num_joints <= KX_AMASS_BODY_JOINTS ||
      !s->mean_hands_axis_angle_90 || !s->betas16)
    return kx_fail(err, KX_E_UNSUPPORTED_FORMAT, "formats: 'amass' needs an smplx22 motion");
  const size_t T = (size_t)m->T;
  const int z_up = kx_options_bool(o, "amass_z_up");
  float *trans = malloc(T * 3 * sizeof(float));
  float *root_orient = malloc(T * 3 * sizeof(float));
  float *pose_body = malloc(T * KX_AMASS_BODY_JOINTS * 3 * sizeof(float));
  double *pose_jaw = calloc(T * 3, sizeof(double));
  double *pose_eye = calloc(T * 6, sizeof(double));
  double *pose_hand = malloc(T * 90 * sizeof(double));
  int rc = -1;
  kx_npz_writer w;
  memset(&w, 0, sizeof w); /* released on every path, also before kx_npz_begin */
  if (!trans || !root_orient || !pose_body || !pose_jaw || !pose_eye || !pose_hand) {
    kx_fail(err, KX_E_INTERNAL, "amass: out of memory for %zu frames", T);
    goto out;
  }

  const double *pelvis_rest = s->neutral_joints[0];
  for (size_t t = 0; t < T; t++) {
    const float *root = m->root_positions + t * 3;
    const float *L = m->local_rot_mats + t * (size_t)m->J * 9;
    double r[3] = {root[0], root[1], root[2]}, rz[3], R[9], AR[9], aa[3];
    if (z_up)
      kx_mat3_vec(kx_amass_z_up, r, rz);
    else
      memcpy(rz, r, sizeof rz);
    for (int k = 0; k < 3; k++) trans[t * 3 + k] = (float)(rz[k] - pelvis_rest[k]);

    kx_mat3_from_f32(L, R);
    if (z_up)
      kx_mat3_mul(kx_amass_z_up, R, AR);
    else
      memcpy(AR, R, sizeof AR);
    kx_mat3_to_axis_angle(AR, aa);
    for (int k = 0; k < 3; k++) root_orient[t * 3 + k] = (float)aa[k];

    for (int j = 1; j <= KX_AMASS_BODY_JOINTS; j++) {
      kx_mat3_from_f32(L + (size_t)j * 9, R);
      kx_mat3_to_axis_angle(R, aa);
      for (int k = 0; k < 3; k++)
        pose_body[(t * KX_AMASS_BODY_JOINTS + (size_t)(j - 1)) * 3 + k] = (float)aa[k];
    }
    memcpy(pose_hand + t * 90, s->mean_hands_axis_angle_90, 90 * sizeof(double));
  }

  int given_betas = 0;
  const float *given = kx_options_floats(o, "betas", &given_betas);
  for (int i = 0; !given && i < m->n_extras; i++) /* an imported AMASS file's own betas */
    if (strcmp(m->extras[i].name, "betas") == 0 && m->extras[i].ndim == 1 &&
        m->extras[i].dtype == KX_DT_F4 && m->extras[i].shape[0] >= 1 &&
        m->extras[i].shape[0] <= 300) { /* the option's own bounds */
      given = m->extras[i].data;
      given_betas = (int)m->extras[i].shape[0];
    }
  const float *betas = given ? given : s->betas16;
  const uint64_t n_betas = given ? (uint64_t)given_betas : 16;
  const int64_t num_betas = (int64_t)n_betas;
  const double frame_rate = m->fps, time_length = (double)T / m->fps;
  uint32_t gender[7], surface[5];
  kx_amass_utf32("neutral", gender, 7);
  kx_amass_utf32("smplx", surface, 5);

  const uint64_t sh_t3[2] = {T, 3}, sh_t63[2] = {T, 63}, sh_t6[2] = {T, 6}, sh_t90[2] = {T, 90};
  if (kx_npz_begin(&w, sink, kx_options_bool(o, "compress"), err) != 0)
    goto out;
  if (kx_npz_add(&w, "trans", "<f4", 2, sh_t3, trans, T * 3 * 4, err) != 0 ||
      kx_npz_add(&w, "root_orient", "<f4", 2, sh_t3, root_orient, T * 3 * 4, err) != 0 ||
      kx_npz_add(&w, "pose_body", "<f4", 2, sh_t63, pose_body, T * 63 * 4, err) != 0 ||
      kx_npz_add(&w, "gender", "<U7", 0, NULL, gender, sizeof gender, err) != 0 ||
      kx_npz_add(&w, "surface_model_type", "<U5", 0, NULL, surface, sizeof surface, err) != 0 ||
      kx_npz_add(&w, "betas", "<f4", 1, &n_betas, betas, n_betas * 4, err) != 0 ||
      kx_npz_add(&w, "num_betas", "<i8", 0, NULL, &num_betas, 8, err) != 0 ||
      kx_npz_add(&w, "mocap_frame_rate", "<f8", 0, NULL, &frame_rate, 8, err) != 0 ||
      kx_npz_add(&w, "pose_jaw", "<f8", 2, sh_t3, pose_jaw, T * 3 * 8, err) != 0 ||
      kx_npz_add(&w, "pose_eye", "<f8", 2, sh_t6, pose_eye, T * 6 * 8, err) != 0 ||
      kx_npz_add(&w, "pose_hand", "<f8", 2, sh_t90, pose_hand, T * 90 * 8, err) != 0 ||
      kx_npz_add(&w, "mocap_time_length", "<f8", 0, NULL, &time_length, 8, err) != 0 ||
      kx_npz_end(&w, err) != 0)
    goto out;
  rc = 0;
out:
  kx_npz_release(&w);
  free(trans);
  free(root_orient);
  free(pose_body);
  free(pose_jaw);
  free(pose_eye);
  free(pose_hand);
  return rc;
}
