/* AMASS NPZ (SMPL-X) → motion on smplx22, the inverse of the AMASS exporter:
 *   local root = Aᵀ R(root_orient), joints 1..21 = R(pose_body), root = Aᵀ (trans + pelvis),
 * A the z-up matrix (identity when the file is Y-up), pelvis = neutral_joints[0].
 * mocap_frame_rate gives the rate (30 when absent); betas are kept as a pass-through array
 * so the AMASS exporter writes them back. Hands, jaw and eyes are not part of the motion. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "import/readers.h"
#include "motion/rotation.h"

static const double Z_UP[9] = {-1, 0, 0, 0, 0, 1, 0, 1, 0};

static int is_float_descr(const char *d) { return strcmp(d, "<f4") == 0 || strcmp(d, "<f8") == 0; }

static double value(const kx_npz_array *a, size_t i) {
  if (a->itemsize == 8) {
    double v;
    memcpy(&v, (const uint8_t *)a->data + i * 8, 8);
    return v;
  }
  float f;
  memcpy(&f, (const uint8_t *)a->data + i * 4, 4);
  return f;
}

/* A float array of shape [T, width] (T = *T when already known, else set). */
static const kx_npz_array *frames(const kx_npz *z, const char *name, int width, uint64_t *T,
                                  kx_error *err) {
  const kx_npz_array *a = kx_npz_get(z, name);
  if (!a)
    return kx_fail(err, KX_E_BAD_REQUEST, "no %s: not an AMASS NPZ", name), NULL;
  if (!is_float_descr(a->descr))
    return kx_fail(err, KX_E_BAD_DTYPE, "%s: dtype %s, <f4 or <f8", name, a->descr), NULL;
  if (a->ndim != 2 || a->shape[1] != (uint64_t)width || (*T && a->shape[0] != *T))
    return kx_fail(err, KX_E_BAD_SHAPE, "%s: shape must be [T,%d] with T the frames of trans", name,
                   width),
           NULL;
  *T = a->shape[0];
  for (size_t i = 0; i < a->shape[0] * (size_t)width; i++)
    if (!isfinite(value(a, i)))
      return kx_fail(err, KX_E_BAD_VALUES, "%s[frame %zu, index %zu]: not finite", name,
                     i / (size_t)width, i % (size_t)width),
             NULL;
  return a;
}

int kx_import_amass(const kx_npz *z, const kx_import_options *o, kx_imported *out, kx_error *err) {
  memset(out, 0, sizeof *out); /* nothing reserved yet (kx_import_reserve) */
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SMPLX22);
  const int J = s->num_joints;
  uint64_t T = 0;
  const kx_npz_array *trans = frames(z, "trans", 3, &T, err);
  if (!trans)
    return -1;
  if (T < 1 || T > KX_IMPORT_MAX_FRAMES)
    return kx_fail(err, KX_E_BAD_SHAPE, "trans: %llu frames", (unsigned long long)T);
  const kx_npz_array *orient = frames(z, "root_orient", 3, &T, err);
  const kx_npz_array *body = orient ? frames(z, "pose_body", 3 * (J - 1), &T, err) : NULL;
  if (!body)
    return -1;
  double fps = 30.0;
  const kx_npz_array *rate = kx_npz_get(z, "mocap_frame_rate");
  if (rate) {
    if (!is_float_descr(rate->descr) || rate->nbytes != rate->itemsize)
      return kx_fail(err, KX_E_BAD_REQUEST, "mocap_frame_rate: must be one float");
    fps = value(rate, 0);
    if (!(fps > 0.0) || !isfinite(fps))
      return kx_fail(err, KX_E_BAD_VALUES, "mocap_frame_rate: %g is not a positive rate", fps);
  }
  if (o->source_fps > 0)
    fps = o->source_fps;
  const kx_npz_array *betas = kx_npz_get(z, "betas");
  float *beta_v = NULL;
  uint64_t n_betas = 0;
  if (betas) {
    if (!is_float_descr(betas->descr) || betas->ndim != 1 || betas->shape[0] < 1 ||
        betas->shape[0] > 300)
      return kx_fail(err, KX_E_BAD_SHAPE, "betas: must be 1 to 300 floats");
    n_betas = betas->shape[0];
  }

  static const double I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  const double *A = o->amass_y_up ? I : Z_UP;
  char what[64]; /* the local rotations and roots here, then the motion built of them */
  snprintf(what, sizeof what, "%llu frames of %d joints", (unsigned long long)T, J);
  if (kx_import_reserve(o, out,
                        T * (36u * (uint64_t)J + 12) + 8 * n_betas +
                            kx_import_one_bytes(KX_SKEL_SMPLX22, T, 4 * n_betas),
                        what, err) != 0)
    return -1;
  float *local = malloc(sizeof(float) * 9 * J * T), *root = malloc(sizeof(float) * 3 * T);
  beta_v = malloc(sizeof(float) * (n_betas ? n_betas : 1));
  int rc = -1;
  if (!local || !root || !beta_v) {
    kx_fail(err, KX_E_INTERNAL, "out of memory for %llu frames", (unsigned long long)T);
    goto done;
  }
  for (uint64_t b = 0; b < n_betas; b++) beta_v[b] = (float)value(betas, b);
  for (uint64_t t = 0; t < T; t++) {
    double aa[3], R[9], L[9], p[3], q[3];
    for (int c = 0; c < 3; c++) aa[c] = value(orient, t * 3 + c);
    kx_axis_angle_to_mat3(aa, R);
    kx_mat3_mul_tn(A, R, L);
    kx_mat3_to_f32(L, local + t * J * 9);
    for (int j = 1; j < J; j++) {
      for (int c = 0; c < 3; c++) aa[c] = value(body, t * 3 * (J - 1) + (size_t)(j - 1) * 3 + c);
      kx_axis_angle_to_mat3(aa, R);
      kx_mat3_to_f32(R, local + (t * J + j) * 9);
    }
    for (int c = 0; c < 3; c++) p[c] = value(trans, t * 3 + c) + s->neutral_joints[0][c];
    kx_mat3_vec(A, p, q); /* Aᵀ = A for both matrices */
    for (int c = 0; c < 3; c++) root[t * 3 + c] = (float)q[c];
  }
  const kx_array_view kept = {"betas", KX_DT_F4, 1, &n_betas, beta_v};
  rc = kx_import_one_with(KX_SKEL_SMPLX22, (int)T, fps, local, root, n_betas ? 1 : 0, &kept, out,
                          err);
done:
  free(local);
  free(root);
  free(beta_v);
  return rc;
}
