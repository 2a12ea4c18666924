/* Benchmark clips: real Kimodo motions cut/tiled to a frame count, plus a synthetic SMPL-X
 * clip; see bench_clips.h. */
#include "request.h"
#include "bench_clips.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>

#include "import/npz_read.h"
#include "motion/rotation.h"

static void clip_init(kxb_clip *c, const char *name, const char *source, const char *skeleton) {
  memset(c, 0, sizeof *c);
  snprintf(c->name, sizeof c->name, "%s", name);
  snprintf(c->source, sizeof c->source, "%s", source);
  c->skeleton = skeleton;
}

void kxb_clip_free(kxb_clip *c) {
  for (int i = 0; i < c->n_arrays; i++) {
    free((void *)c->arrays[i].data);
    free((void *)c->arrays[i].name);
  }
  memset(c, 0, sizeof *c);
}

size_t kxb_clip_payload_bytes(const kxb_clip *c) {
  size_t total = 0;
  for (int i = 0; i < c->n_arrays; i++) {
    const kx_client_array *a = &c->arrays[i];
    size_t n = strcmp(a->dtype, "<f8") == 0 ? 8 : strcmp(a->dtype, "<f4") == 0 ? 4 : 1;
    for (int d = 0; d < a->ndim; d++) n *= (size_t)a->shape[d];
    total += n;
  }
  return total;
}

int kxb_clip_from_example(const char *data_dir, const char *example, const char *name,
                          const char *skeleton, int T, kxb_clip *c, kx_error *err) {
  char path[1024];
  snprintf(path, sizeof path, "%s/examples/%s/motion.npz", data_dir, example);
  kx_npz z;
  if (kx_npz_read_file(path, &z, err) < 0)
    return -1;
  clip_init(c, name, example, skeleton);
  int rc = -1;
  for (int i = 0; i < z.n && c->n_arrays < KXB_MAX_ARRAYS; i++) {
    const kx_npz_array *a = &z.arrays[i];
    if (a->ndim < 1 || a->shape[0] < 1)
      continue;
    size_t row = a->itemsize;
    for (int d = 1; d < a->ndim; d++) row *= (size_t)a->shape[d];
    int T0 = (int)a->shape[0];
    uint8_t *data = malloc(row * (size_t)T);
    char *nm = strdup(a->name);
    if (data == NULL || nm == NULL) {
      free(data);
      free(nm);
      kx_fail(err, KX_E_INTERNAL, "bench: out of memory");
      goto out;
    }
    for (int t = 0; t < T; t++)
      memcpy(data + (size_t)t * row, (const uint8_t *)a->data + (size_t)(t % T0) * row, row);
    kx_client_array *ca = &c->arrays[c->n_arrays++];
    ca->name = nm;
    ca->dtype = strcmp(a->descr, "|b1") == 0 ? "|b1" : strcmp(a->descr, "<f8") == 0 ? "<f8" : "<f4";
    ca->ndim = a->ndim;
    memcpy(ca->shape, a->shape, sizeof ca->shape);
    ca->shape[0] = (uint64_t)T;
    ca->data = data;
    if (strcmp(a->name, "global_rot_mats") == 0)
      c->J = (int)a->shape[1];
  }
  c->T = T;
  rc = 0;
out:
  kx_npz_free(&z);
  if (rc < 0)
    kxb_clip_free(c);
  return rc;
}

int kxb_clip_smplx(const char *name, int T, kxb_clip *c, kx_error *err) {
  const int J = 22;
  clip_init(c, name, "synthetic", "smplx22");
  float *rot = malloc(sizeof(float) * 9 * (size_t)J * (size_t)T);
  float *root = malloc(sizeof(float) * 3 * (size_t)T);
  if (rot == NULL || root == NULL) {
    free(rot);
    free(root);
    return kx_fail(err, KX_E_INTERNAL, "bench: out of memory");
  }
  /* smooth joint swings of a few tenths of a radian, a root walking forward at 1.2 m/s */
  for (int t = 0; t < T; t++) {
    for (int j = 0; j < J; j++) {
      double aa[3], m[9];
      for (int k = 0; k < 3; k++) aa[k] = 0.35 * sin(0.07 * t * (1 + 0.1 * j) + 1.3 * j + 2.1 * k);
      kx_axis_angle_to_mat3(aa, m);
      kx_mat3_to_f32(m, rot + ((size_t)t * J + j) * 9);
    }
    root[t * 3 + 0] = (float)(0.05 * sin(0.2 * t));
    root[t * 3 + 1] = (float)(0.9 + 0.02 * sin(0.4 * t));
    root[t * 3 + 2] = (float)(1.2 * t / 30.0);
  }
  c->arrays[0] = (kx_client_array){.name = strdup("local_rot_mats"),
                                   .dtype = "<f4",
                                   .ndim = 4,
                                   .shape = {(uint64_t)T, (uint64_t)J, 3, 3},
                                   .data = rot};
  c->arrays[1] = (kx_client_array){.name = strdup("root_positions"),
                                   .dtype = "<f4",
                                   .ndim = 2,
                                   .shape = {(uint64_t)T, 3},
                                   .data = root};
  c->n_arrays = 2;
  c->T = T;
  c->J = J;
  if (c->arrays[0].name == NULL || c->arrays[1].name == NULL) {
    kxb_clip_free(c);
    return kx_fail(err, KX_E_INTERNAL, "bench: out of memory");
  }
  return 0;
}

int kxb_clip_soma77_moving(const kxb_clip *base, const char *name, kxb_clip *c, kx_error *err) {
  kx_motion m;
  if (kxb_clip_motion(base, &m, err) < 0)
    return -1;
  const int T = m.T, J = m.J;
  clip_init(c, name, base->source, "somaskel77");
  float *rot = malloc(sizeof(float) * 9 * (size_t)J * (size_t)T);
  float *root = malloc(sizeof(float) * 3 * (size_t)T);
  char *n0 = strdup("local_rot_mats"), *n1 = strdup("root_positions");
  if (!rot || !root || !n0 || !n1) {
    free(rot);
    free(root);
    free(n0);
    free(n1);
    kx_motion_free(&m);
    return kx_fail(err, KX_E_INTERNAL, "bench: out of memory");
  }
  for (int t = 0; t < T; t++)
    for (int j = 0; j < J; j++) {
      double aa[3], d[9], l[9], out[9];
      for (int k = 0; k < 3; k++) aa[k] = 0.02 * sin(0.11 * t + 0.7 * j + 1.9 * k);
      kx_axis_angle_to_mat3(aa, d);
      kx_mat3_from_f32(m.local_rot_mats + ((size_t)t * J + j) * 9, l);
      kx_mat3_mul(l, d, out);
      kx_mat3_to_f32(out, rot + ((size_t)t * J + j) * 9);
    }
  memcpy(root, m.root_positions, sizeof(float) * 3 * (size_t)T);
  c->arrays[0] = (kx_client_array){
      .name = n0, .dtype = "<f4", .ndim = 4, .shape = {(uint64_t)T, (uint64_t)J, 3, 3}, .data = rot};
  c->arrays[1] = (kx_client_array){
      .name = n1, .dtype = "<f4", .ndim = 2, .shape = {(uint64_t)T, 3}, .data = root};
  c->n_arrays = 2;
  c->T = T;
  c->J = J;
  kx_motion_free(&m);
  return 0;
}

int kxb_clip_motion(const kxb_clip *c, kx_motion *m, kx_error *err) {
  kx_export_opts opts = {.skeleton = c->skeleton, .output = "bench", .n_formats = -1};
  char *json = NULL;
  uint64_t plen = 0;
  if (kx_client_export_header(c->arrays, c->n_arrays, &opts, &json, &plen, err) < 0)
    return -1;
  int rc = -1;
  kx_request *req = calloc(1, sizeof *req);
  uint8_t *payload = malloc(plen ? plen : 1);
  if (req == NULL || payload == NULL) {
    kx_fail(err, KX_E_INTERNAL, "bench: out of memory");
    goto out;
  }
  if (kx_request_parse(json, strlen(json), plen, req, err) < 0)
    goto out;
  for (int i = 0; i < c->n_arrays; i++) {
    const kx_array_desc *d = kx_request_array(req, c->arrays[i].name);
    if (d == NULL) {
      kx_fail(err, KX_E_INTERNAL, "bench: %s missing from the parsed request", c->arrays[i].name);
      goto out;
    }
    memcpy(payload + d->offset, c->arrays[i].data, (size_t)d->nbytes);
  }
  rc = kx_request_motion(req, payload, 0, m, err);
out:
  free(json);
  free(req);
  free(payload);
  return rc;
}
