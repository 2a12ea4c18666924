/* kx_motion_build from array views: validation (messages name array, sample, frame,
 * joint), local/global derivation, SOMA 30 -> 77 against the numpy reference, f8 input.
 * (The hierarchy helpers: test_kinematics.c; a request's slicing into views:
 * service/test_request_export.c.) */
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

#include "motion/motion.h"
#include "motion/rotation.h"
#include "randrot.h"
#include "testutil.h"

/* ---- array builder ------------------------------------------------------ */

/* One payload of B samples (batched: each array's leading dimension is B), as a request or
 * a file would hold them; b_motion builds one sample from views into it. */
typedef struct builder {
  kx_skel_id skel;
  double fps;
  int batched;
  uint32_t B, T;
  int n;
  char names[KX_MOTION_MAX_ARRAYS][KX_NAME_MAX];
  kx_dtype dtype[KX_MOTION_MAX_ARRAYS];
  int ndim[KX_MOTION_MAX_ARRAYS];
  uint64_t shape[KX_MOTION_MAX_ARRAYS][KX_MAX_DIMS];
  size_t offset[KX_MOTION_MAX_ARRAYS], nbytes[KX_MOTION_MAX_ARRAYS];
  uint8_t *payload;
  size_t len;
  int aligned; /* b_init_aligned: no padding, so <f4 arrays of whole floats stay aligned */
} builder;

static void b_init(builder *b, kx_skel_id skel, int batched, uint32_t B, uint32_t T) {
  memset(b, 0, sizeof *b);
  b->skel = skel;
  b->fps = 30;
  b->batched = batched;
  b->B = B;
  b->T = T;
  /* one byte of padding first, so no array is aligned: the reader must memcpy */
  b->payload = calloc(1, 1);
  b->len = 1;
}

/* As b_init, but every array starts where the last ended, at offset 0 first. */
static void b_init_aligned(builder *b, kx_skel_id skel, uint32_t T) {
  b_init(b, skel, 0, 1, T);
  b->len = 0;
  b->aligned = 1;
}

/* Appends an array; data is in the given dtype already. Returns the payload copy, valid
 * until the next b_add (the payload is realloc'd). */
static void *b_add(builder *b, const char *name, kx_dtype dt, int ndim, const uint64_t *shape,
                   const void *data) {
  assert_true(b->n < KX_MOTION_MAX_ARRAYS);
  int i = b->n++;
  snprintf(b->names[i], sizeof b->names[i], "%s", name);
  b->dtype[i] = dt;
  b->ndim[i] = ndim;
  uint64_t n = 1;
  for (int d = 0; d < ndim; d++) n *= (b->shape[i][d] = shape[d]);
  b->nbytes[i] = n * kx_dtype_size(dt);
  b->offset[i] = b->len;
  b->payload = realloc(b->payload, b->len + b->nbytes[i] + 3);
  assert_non_null(b->payload);
  memcpy(b->payload + b->len, data, b->nbytes[i]);
  b->len += b->nbytes[i] + (b->aligned ? 0 : 3); /* odd gaps keep the next array unaligned too */
  return b->payload + b->offset[i];
}

/* Array i's bytes in the payload. */
static uint8_t *b_data(const builder *b, int i) { return b->payload + b->offset[i]; }

/* Sample `sample` built by kx_motion_build from views into the payload (the batch
 * dimension dropped, the sample's 1/B of each array's bytes). */
static int b_motion(const builder *b, int sample, kx_motion *out, kx_error *err) {
  const int lead = b->batched ? 1 : 0;
  kx_array_view v[KX_MOTION_MAX_ARRAYS];
  for (int i = 0; i < b->n; i++)
    v[i] = (kx_array_view){.name = b->names[i],
                           .dtype = b->dtype[i],
                           .ndim = b->ndim[i] - lead,
                           .shape = b->shape[i] + lead,
                           .data = b_data(b, i) + (size_t)sample * (b->nbytes[i] / b->B)};
  kx_motion_input in = {.skeleton = b->skel,
                        .T = (int)b->T,
                        .fps = b->fps,
                        .sample = sample,
                        .n_arrays = b->n,
                        .arrays = v};
  return kx_motion_build(&in, out, err);
}

static void b_free(builder *b) { free(b->payload); }

/* float32 values at an unaligned payload position */
static void put_f32(void *base, size_t i, float v) { memcpy((uint8_t *)base + i * 4, &v, 4); }

/* ---- helpers -------------------------------------------------------------- */

static void *read_file(const char *rel, size_t *len) {
  char path[1024];
  snprintf(path, sizeof path, "%s/%s", kx_test_data_dir(), rel);
  return kx_test_slurp(path, len);
}

/* ---- against the numpy reference (tests/data/reference) ------------------ */

static void check_reference_example(const char *name, const cJSON *ex) {
  const char *skel = cJSON_GetObjectItem(ex, "skeleton")->valuestring;
  kx_skel_id id = KX_SKEL_COUNT;
  for (kx_skel_id i = 0; i < KX_SKEL_COUNT; i++)
    if (strcmp(kx_skeleton_get(i)->name, skel) == 0)
      id = i;
  assert_true(id != KX_SKEL_COUNT);
  const cJSON *in = cJSON_GetObjectItem(ex, "input");
  const cJSON *exp = cJSON_GetObjectItem(ex, "expected");
  const cJSON *first = cJSON_GetObjectItem(cJSON_GetObjectItem(in, "global_rot_mats"), "shape");
  uint32_t T = (uint32_t)cJSON_GetArrayItem(first, 0)->valueint;
  builder b;
  b_init(&b, id, 0, 1, T);
  const cJSON *it;
  cJSON_ArrayForEach(it, in) {
    size_t len;
    char rel[512];
    snprintf(rel, sizeof rel, "reference/%s", cJSON_GetObjectItem(it, "file")->valuestring);
    void *data = read_file(rel, &len);
    const cJSON *shape = cJSON_GetObjectItem(it, "shape");
    uint64_t sh[KX_MAX_DIMS];
    int nd = cJSON_GetArraySize(shape);
    for (int i = 0; i < nd; i++) sh[i] = (uint64_t)cJSON_GetArrayItem(shape, i)->valueint;
    int is_bool = strcmp(cJSON_GetObjectItem(it, "dtype")->valuestring, "|u1") == 0;
    b_add(&b, it->string, is_bool ? KX_DT_B1 : KX_DT_F4, nd, sh, data);
    free(data);
  }
  kx_motion m;
  kx_error err = {0};
  int rc = b_motion(&b, 0, &m, &err);
  if (rc != 0)
    fail_msg("%s: %s", name, err.message);
  assert_int_equal(m.T, (int)T);
  assert_int_equal(m.input_skeleton, id);
  assert_int_equal(m.skel->id, id == KX_SKEL_SOMA30 ? KX_SKEL_SOMA77 : id);
  assert_int_equal(m.J, m.skel->num_joints);
  assert_null(m.smooth_root_pos);
  assert_null(m.global_root_heading);
  assert_int_equal(m.n_extras, 0);
  cJSON_ArrayForEach(it, exp) {
    size_t len;
    char rel[512];
    snprintf(rel, sizeof rel, "reference/%s", cJSON_GetObjectItem(it, "file")->valuestring);
    void *want = read_file(rel, &len);
    const char *k = it->string;
    if (strcmp(k, "foot_contacts") == 0) {
      assert_non_null(m.foot_contacts);
      assert_int_equal(len, (size_t)T * 4);
      assert_memory_equal(m.foot_contacts, want, len);
    } else {
      const float *got = strcmp(k, "local_rot_mats") == 0    ? m.local_rot_mats
                         : strcmp(k, "global_rot_mats") == 0 ? m.global_rot_mats
                         : strcmp(k, "posed_joints") == 0    ? m.posed_joints
                         : strcmp(k, "root_positions") == 0  ? m.root_positions
                                                             : NULL;
      if (!got)
        fail_msg("%s: unexpected reference array %s", name, k);
      size_t per = strstr(k, "rot_mats") ? 9 : 3;
      size_t n = strcmp(k, "root_positions") == 0 ? (size_t)T * 3 : (size_t)T * m.J * per;
      assert_int_equal(len, n * 4);
      double d = max_diff_f32(got, want, n);
      /* float32 rounding of differently ordered sums; a wrong rule is off by >> 1e-3 */
      const double tol = 2e-6;
      if (!(d <= tol))
        fail_msg("%s: %s differs from the reference by %g", name, k, d);
    }
    free(want);
  }
  if (id == KX_SKEL_SOMA30) {
    /* hands not driven by the 30-joint motion keep the relaxed local rotations */
    const kx_skeleton *s77 = m.skel;
    int thumb2 = kx_skeleton_joint(s77, "LeftHandThumb2");
    for (int t = 0; t < (int)T; t++)
      assert_memory_equal(m.local_rot_mats + ((size_t)t * 77 + thumb2) * 9,
                          s77->relaxed_hands_local[thumb2], 9 * sizeof(float));
  } else {
    /* posed_joints on the export skeleton pass through bit for bit */
    size_t len;
    char rel[512];
    const cJSON *pj = cJSON_GetObjectItem(in, "posed_joints");
    assert_non_null(pj);
    snprintf(rel, sizeof rel, "reference/%s", cJSON_GetObjectItem(pj, "file")->valuestring);
    void *given = read_file(rel, &len);
    assert_int_equal(len, (size_t)T * m.J * 3 * 4);
    assert_memory_equal(m.posed_joints, given, len);
    free(given);
  }
  kx_motion_free(&m);
  b_free(&b);
}

static void test_reference_examples(void **state) {
  (void)state;
  size_t len;
  char *text = read_file("reference/motion_reference.json", &len);
  cJSON *j = cJSON_Parse(text);
  free(text);
  assert_non_null(j);
  const cJSON *exs = cJSON_GetObjectItem(j, "examples");
  assert_true(cJSON_GetArraySize(exs) >= 2);
  const cJSON *ex;
  int soma = 0;
  cJSON_ArrayForEach(ex, exs) {
    check_reference_example(ex->string, ex);
    soma += strcmp(cJSON_GetObjectItem(ex, "skeleton")->valuestring, "somaskel30") == 0;
  }
  assert_true(soma >= 1);
  cJSON_Delete(j);
}

/* ---- validation ----------------------------------------------------------- */

/* SOMA30 arrays of B samples: global_rot_mats (random), posed_joints, foot_contacts. */
static float *g_soma_rots;
static void soma_arrays(builder *b, uint32_t B, uint32_t T, void **g, void **p, void **fc) {
  const int J = 30;
  b_init(b, KX_SKEL_SOMA30, B > 1, B, T);
  size_t n = (size_t)B * T * J;
  float *rots = random_rots(n);
  float *pos = calloc(n * 3, sizeof(float));
  uint8_t *contacts = calloc((size_t)B * T * 4, 1);
  for (size_t i = 0; i < n * 3; i++) pos[i] = (float)(rnd() - 0.5);
  for (size_t i = 0; i < (size_t)B * T * 4; i++) contacts[i] = rnd() < 0.5;
  uint64_t sg[6], sp[5], sf[4];
  int o = 0;
  if (B > 1) {
    sg[0] = sp[0] = sf[0] = B;
    o = 1;
  }
  sg[o] = sp[o] = sf[o] = T;
  sg[o + 1] = sp[o + 1] = J;
  sg[o + 2] = sg[o + 3] = sp[o + 2] = 3;
  sf[o + 1] = 4;
  b_add(b, "global_rot_mats", KX_DT_F4, o + 4, sg, rots);
  b_add(b, "posed_joints", KX_DT_F4, o + 3, sp, pos);
  b_add(b, "foot_contacts", KX_DT_B1, o + 2, sf, contacts);
  /* taken after the last b_add: each may move the payload */
  if (g)
    *g = b_data(b, 0);
  if (p)
    *p = b_data(b, 1);
  if (fc)
    *fc = b_data(b, 2);
  free(g_soma_rots);
  g_soma_rots = rots;
  free(pos);
  free(contacts);
}

static void expect_error(builder *b, int sample, kx_code code, const char *message) {
  kx_motion m;
  kx_error err = {0};
  memset(&m, 0x5a, sizeof m);
  int rc = b_motion(b, sample, &m, &err);
  assert_int_equal(rc, -1);
  if (strcmp(err.message, message) != 0)
    fail_msg("got \"%s\", want \"%s\"", err.message, message);
  assert_int_equal(err.code, code);
  /* nothing left allocated: the motion is zeroed */
  assert_null(m.local_rot_mats);
  assert_null(m.extras);
  kx_motion_free(&m);
}

static void test_validation_nan_posed(void **state) {
  (void)state;
  builder b;
  void *p;
  soma_arrays(&b, 1, 5, NULL, &p, NULL);
  put_f32(p, (3 * 30 + 2) * 3 + 1, NAN); /* frame 3, joint 2 (Spine2), y */
  expect_error(&b, 0, KX_E_BAD_VALUES,
               "posed_joints[sample 0, frame 3, joint 2 (Spine2)]: value nan is not finite");
  put_f32(p, (3 * 30 + 2) * 3 + 1, 0.0f);
  put_f32(p, (4 * 30 + 29) * 3, -INFINITY);
  expect_error(
      &b, 0, KX_E_BAD_VALUES,
      "posed_joints[sample 0, frame 4, joint 29 (RightToeBase)]: value -inf is not finite");
  b_free(&b);
}

static void test_validation_scaled_rotation(void **state) {
  (void)state;
  builder b;
  void *g;
  soma_arrays(&b, 2, 20, &g, NULL, NULL);
  /* sample 1, frame 17, joint 11 (LeftArm): 1.01 R */
  size_t m = ((size_t)1 * 20 * 30 + 17 * 30 + 11) * 9;
  double r[9];
  for (int c = 0; c < 9; c++) {
    r[c] = 1.01 * (double)g_soma_rots[m + c];
    put_f32(g, m + c, (float)r[c]);
  }
  /* sample 0 is fine */
  kx_motion mo;
  kx_error err = {0};
  assert_int_equal(b_motion(&b, 0, &mo, &err), 0);
  kx_motion_free(&mo);
  char want[256];
  double eo, ed, rf[9];
  for (int c = 0; c < 9; c++) { /* the message reports the float32 values it read */
    float f;
    memcpy(&f, (uint8_t *)g + (m + c) * 4, 4);
    rf[c] = f;
  }
  kx_mat3_rotation_error(rf, &eo, &ed);
  assert_true(fabs(eo - 0.0201) < 1e-5);
  snprintf(want, sizeof want,
           "global_rot_mats[sample 1, frame 17, joint 11 (LeftArm)]: not a rotation "
           "(|R\u1d40R\u2212I| = %.3g, det = %.6g)",
           eo, kx_mat3_det(rf));
  assert_non_null(strstr(want, "= 0.0201, det = 1.0303"));
  expect_error(&b, 1, KX_E_BAD_VALUES, want);
  b_free(&b);
}

static void test_validation_reflection(void **state) {
  (void)state;
  builder b;
  void *g;
  soma_arrays(&b, 1, 4, &g, NULL, NULL);
  size_t m = (size_t)(2 * 30 + 4) * 9; /* frame 2, joint 4 (Neck1) */
  for (int c = 0; c < 9; c++) put_f32(g, m + c, -g_soma_rots[m + c]);
  kx_motion mo;
  kx_error err = {0};
  assert_int_equal(b_motion(&b, 0, &mo, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_VALUES);
  assert_non_null(
      strstr(err.message, "global_rot_mats[sample 0, frame 2, joint 4 (Neck1)]: not a rotation"));
  assert_non_null(strstr(err.message, "det = -1)"));
  b_free(&b);
}

/* A NaN inside a rotation matrix is reported as a value that is not finite (checked as it
 * is read, before that matrix's rotation check), also for <f8 input. */
static void test_validation_nan_in_rotation(void **state) {
  (void)state;
  builder b;
  void *g;
  soma_arrays(&b, 1, 4, &g, NULL, NULL);
  put_f32(g, (size_t)(3 * 30 + 7) * 9 + 4, NAN); /* frame 3, joint 7 (Jaw), m11 */
  expect_error(&b, 0, KX_E_BAD_VALUES,
               "global_rot_mats[sample 0, frame 3, joint 7 (Jaw)]: value nan is not finite");
  b_free(&b);

  const uint32_t T = 2;
  const size_t n = (size_t)T * 30 * 9;
  float *loc = random_rots((size_t)T * 30);
  double *loc64 = malloc(n * sizeof(double));
  assert_non_null(loc64);
  for (size_t i = 0; i < n; i++) loc64[i] = loc[i];
  loc64[(size_t)(1 * 30 + 2) * 9 + 8] = -INFINITY; /* frame 1, joint 2 (Spine2), m22 */
  uint64_t sl[4] = {T, 30, 3, 3};
  b_init(&b, KX_SKEL_SOMA30, 0, 1, T);
  b_add(&b, "local_rot_mats", KX_DT_F8, 4, sl, loc64);
  expect_error(&b, 0, KX_E_BAD_VALUES,
               "local_rot_mats[sample 0, frame 1, joint 2 (Spine2)]: value -inf is not finite");
  b_free(&b);
  free(loc);
  free(loc64);
}

static void test_validation_bool(void **state) {
  (void)state;
  builder b;
  void *fc;
  soma_arrays(&b, 3, 6, NULL, NULL, &fc);
  ((uint8_t *)fc)[(2 * 6 + 5) * 4 + 3] = 2; /* sample 2, frame 5, contact 3 */
  expect_error(&b, 2, KX_E_BAD_VALUES,
               "foot_contacts[sample 2, frame 5, index 3]: 2 is not a boolean (0 or 1)");
  kx_motion mo;
  kx_error err = {0};
  assert_int_equal(b_motion(&b, 1, &mo, &err), 0);
  kx_motion_free(&mo);
  /* an extra boolean array too */
  uint8_t flags[3 * 6 * 2] = {0};
  flags[(1 * 6 + 4) * 2 + 1] = 255;
  uint64_t sh[3] = {3, 6, 2};
  b_add(&b, "flags", KX_DT_U1, 3, sh, flags);
  b_data(&b, 2)[(2 * 6 + 5) * 4 + 3] = 1;
  expect_error(&b, 1, KX_E_BAD_VALUES,
               "flags[sample 1, frame 4, index (1)]: 255 is not a boolean (0 or 1)");
  b_free(&b);
}

static void test_validation_extras_and_f8(void **state) {
  (void)state;
  builder b;
  soma_arrays(&b, 1, 3, NULL, NULL, NULL);
  float ex[3 * 2 * 2] = {0};
  ex[(2 * 2 + 1) * 2 + 0] = INFINITY;
  uint64_t sh[3] = {3, 2, 2};
  b_add(&b, "extra_vals", KX_DT_F4, 3, sh, ex);
  expect_error(&b, 0, KX_E_BAD_VALUES,
               "extra_vals[sample 0, frame 2, index (1, 0)]: value inf is not finite");
  b_free(&b);

  /* an extra not shaped by T, and a scalar */
  soma_arrays(&b, 1, 3, NULL, NULL, NULL);
  double v[5] = {1, 2, 3, NAN, 5};
  uint64_t s5[1] = {5};
  b_add(&b, "weights", KX_DT_F8, 1, s5, v);
  expect_error(&b, 0, KX_E_BAD_VALUES, "weights[sample 0, index (3)]: value nan is not finite");
  b_free(&b);

  /* f8 beyond float32 */
  soma_arrays(&b, 1, 3, NULL, NULL, NULL);
  double root[9] = {0, 1, 0, 0, 1e300, 0, 0, 1, 0};
  uint64_t sr[2] = {3, 3};
  b_add(&b, "root_positions", KX_DT_F8, 2, sr, root);
  expect_error(&b, 0, KX_E_BAD_VALUES,
               "root_positions[sample 0, frame 1, index 1]: value 1e+300 overflows float32");
  b_free(&b);
}

/* ---- normalisation rules --------------------------------------------------- */

static void test_f8_input_and_defaults(void **state) {
  (void)state;
  const uint32_t T = 3;
  const int J = 22;
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SMPLX22);
  float *g32 = random_rots((size_t)T * J);
  double *g64 = malloc((size_t)T * J * 9 * sizeof(double));
  for (size_t i = 0; i < (size_t)T * J * 9; i++)
    g64[i] = (double)g32[i] + 1e-9; /* not float-exact */
  uint64_t sg[4] = {T, (uint64_t)J, 3, 3};
  builder b;
  b_init(&b, KX_SKEL_SMPLX22, 0, 1, T);
  b_add(&b, "global_rot_mats", KX_DT_F8, 4, sg, g64);
  kx_motion m;
  kx_error err = {0};
  assert_int_equal(b_motion(&b, 0, &m, &err), 0);
  for (size_t i = 0; i < (size_t)T * J * 9; i++) assert_true(m.global_rot_mats[i] == (float)g64[i]);
  /* no root, no posed: the neutral pelvis (not the origin for SMPL-X) */
  for (uint32_t t = 0; t < T; t++)
    for (int c = 0; c < 3; c++) {
      assert_true(m.root_positions[t * 3 + c] == (float)s->neutral_joints[0][c]);
      assert_true(m.posed_joints[(size_t)t * J * 3 + c] == (float)s->neutral_joints[0][c]);
    }
  assert_true(s->neutral_joints[0][1] != 0.0);
  /* local derived: L[j] = G[parent]ᵀ G[j] */
  float *l = malloc((size_t)T * J * 9 * 4);
  kx_motion_local_from_global(s, (int)T, m.global_rot_mats, l);
  assert_memory_equal(m.local_rot_mats, l, (size_t)T * J * 9 * 4);
  free(l);
  kx_motion_free(&m);
  b_free(&b);

  /* posed given, root not: root = posed[:, 0]; posed passes through on the export skeleton */
  float *pos = malloc((size_t)T * J * 3 * 4);
  for (size_t i = 0; i < (size_t)T * J * 3; i++) pos[i] = (float)(rnd() * 3);
  uint64_t sp[3] = {T, (uint64_t)J, 3};
  b_init(&b, KX_SKEL_SMPLX22, 0, 1, T);
  b_add(&b, "global_rot_mats", KX_DT_F4, 4, sg, g32);
  b_add(&b, "posed_joints", KX_DT_F4, 3, sp, pos);
  assert_int_equal(b_motion(&b, 0, &m, &err), 0);
  assert_memory_equal(m.posed_joints, pos, (size_t)T * J * 3 * 4);
  for (uint32_t t = 0; t < T; t++)
    assert_memory_equal(m.root_positions + t * 3, pos + (size_t)t * J * 3, 12);
  kx_motion_free(&m);
  b_free(&b);

  /* both local and global given: both kept as given, even if they disagree */
  float *loc = random_rots((size_t)T * J);
  b_init(&b, KX_SKEL_SMPLX22, 0, 1, T);
  b_add(&b, "global_rot_mats", KX_DT_F4, 4, sg, g32);
  b_add(&b, "local_rot_mats", KX_DT_F4, 4, sg, loc);
  assert_int_equal(b_motion(&b, 0, &m, &err), 0);
  assert_memory_equal(m.global_rot_mats, g32, (size_t)T * J * 9 * 4);
  assert_memory_equal(m.local_rot_mats, loc, (size_t)T * J * 9 * 4);
  kx_motion_free(&m);
  b_free(&b);
  free(loc);
  free(pos);
  free(g32);
  free(g64);
}

static void test_soma30_given_root_and_local(void **state) {
  (void)state;
  /* local_rot_mats input on 30 joints + explicit root: slots filled, root kept */
  const uint32_t T = 2;
  float *loc = random_rots((size_t)T * 30);
  float root[6] = {0.1f, 0.9f, -0.2f, 0.3f, 1.0f, 0.4f};
  uint64_t sl[4] = {T, 30, 3, 3}, sr[2] = {T, 3};
  builder b;
  b_init(&b, KX_SKEL_SOMA30, 0, 1, T);
  b_add(&b, "local_rot_mats", KX_DT_F4, 4, sl, loc);
  b_add(&b, "root_positions", KX_DT_F4, 2, sr, root);
  kx_motion m;
  kx_error err = {0};
  assert_int_equal(b_motion(&b, 0, &m, &err), 0);
  const kx_skeleton *s30 = kx_skeleton_get(KX_SKEL_SOMA30), *s77 = m.skel;
  assert_int_equal(s77->id, KX_SKEL_SOMA77);
  assert_int_equal(m.J, 77);
  assert_int_equal(m.input_skeleton, KX_SKEL_SOMA30);
  /* the block starts 1 KiB into a page: the NPZ's kernel copy of it is then in its fast case */
  assert_int_equal((uintptr_t)m.local_rot_mats % 4096, 1024);
  int mapped[77] = {0};
  for (int j = 0; j < 30; j++) mapped[s30->index_in_somaskel77[j]] = 1;
  for (uint32_t t = 0; t < T; t++) {
    for (int j = 0; j < 30; j++)
      assert_memory_equal(m.local_rot_mats + ((size_t)t * 77 + s30->index_in_somaskel77[j]) * 9,
                          loc + ((size_t)t * 30 + j) * 9, 36);
    for (int k = 0; k < 77; k++)
      if (!mapped[k])
        assert_memory_equal(m.local_rot_mats + ((size_t)t * 77 + k) * 9,
                            s77->relaxed_hands_local[k], 36);
    assert_memory_equal(m.root_positions + t * 3, root + t * 3, 12);
    assert_memory_equal(m.posed_joints + (size_t)t * 77 * 3, root + t * 3, 12);
  }
  float *g = malloc((size_t)T * 77 * 9 * 4), *p = malloc((size_t)T * 77 * 3 * 4);
  kx_motion_global_from_local(s77, (int)T, m.local_rot_mats, g);
  kx_motion_fk(s77, (int)T, g, root, p);
  assert_memory_equal(m.global_rot_mats, g, (size_t)T * 77 * 9 * 4);
  assert_memory_equal(m.posed_joints, p, (size_t)T * 77 * 3 * 4);
  free(g);
  free(p);
  kx_motion_free(&m);
  b_free(&b);
  free(loc);
}

/* SOMA30 with both rotation arrays (locals as <f8, globals unrelated): the 77-joint motion
 * is built from the locals alone, the same as from the locals as <f4 without globals. */
static void test_soma30_given_local_and_global(void **state) {
  (void)state;
  const uint32_t T = 3;
  const size_t n = (size_t)T * 30 * 9;
  float *loc = random_rots((size_t)T * 30), *other = random_rots((size_t)T * 30);
  double *loc64 = malloc(n * sizeof(double));
  assert_non_null(loc64);
  for (size_t i = 0; i < n; i++) loc64[i] = loc[i];
  uint64_t sl[4] = {T, 30, 3, 3};
  builder both, only;
  b_init(&both, KX_SKEL_SOMA30, 0, 1, T);
  b_add(&both, "global_rot_mats", KX_DT_F4, 4, sl, other);
  b_add(&both, "local_rot_mats", KX_DT_F8, 4, sl, loc64);
  b_init(&only, KX_SKEL_SOMA30, 0, 1, T);
  b_add(&only, "local_rot_mats", KX_DT_F4, 4, sl, loc);
  kx_motion mb, mo;
  kx_error err = {0};
  assert_int_equal(b_motion(&both, 0, &mb, &err), 0);
  assert_int_equal(b_motion(&only, 0, &mo, &err), 0);
  assert_int_equal(mb.J, 77);
  assert_memory_equal(mb.local_rot_mats, mo.local_rot_mats, (size_t)T * 77 * 9 * 4);
  assert_memory_equal(mb.global_rot_mats, mo.global_rot_mats, (size_t)T * 77 * 9 * 4);
  assert_memory_equal(mb.posed_joints, mo.posed_joints, (size_t)T * 77 * 3 * 4);
  kx_motion_free(&mb);
  kx_motion_free(&mo);
  b_free(&both);
  b_free(&only);
  free(loc);
  free(other);
  free(loc64);
}

/* SOMA30 from globals as a request brings them (aligned <f4, which the build reads in
 * place), the same bits as from an unaligned copy and from <f8; a bad rotation in the
 * aligned array is still named by frame and joint. */
static void test_soma30_globals_aligned(void **state) {
  (void)state;
  const uint32_t T = 5;
  const size_t n = (size_t)T * 30 * 9;
  float *glob = random_rots((size_t)T * 30);
  double *glob64 = malloc(n * sizeof(double));
  float *posed = calloc((size_t)T * 30 * 3, sizeof(float));
  assert_non_null(glob64);
  assert_non_null(posed);
  for (size_t i = 0; i < n; i++) glob64[i] = glob[i];
  for (uint32_t t = 0; t < T; t++) posed[(size_t)t * 90 + 1] = 0.9f + 0.01f * (float)t;
  uint64_t sg[4] = {T, 30, 3, 3}, sp[3] = {T, 30, 3};
  builder ba, bu, b8;
  b_init_aligned(&ba, KX_SKEL_SOMA30, T);
  b_add(&ba, "posed_joints", KX_DT_F4, 3, sp, posed);
  b_add(&ba, "global_rot_mats", KX_DT_F4, 4, sg, glob);
  assert_int_equal((uintptr_t)b_data(&ba, 1) % 4, 0);
  b_init(&bu, KX_SKEL_SOMA30, 0, 1, T);
  b_add(&bu, "global_rot_mats", KX_DT_F4, 4, sg, glob);
  b_add(&bu, "posed_joints", KX_DT_F4, 3, sp, posed);
  assert_int_not_equal((uintptr_t)b_data(&bu, 0) % 4, 0);
  b_init_aligned(&b8, KX_SKEL_SOMA30, T);
  b_add(&b8, "posed_joints", KX_DT_F4, 3, sp, posed);
  b_add(&b8, "global_rot_mats", KX_DT_F8, 4, sg, glob64);
  kx_motion ma, mu, m8;
  kx_error err = {0};
  assert_int_equal(b_motion(&ba, 0, &ma, &err), 0);
  assert_int_equal(b_motion(&bu, 0, &mu, &err), 0);
  assert_int_equal(b_motion(&b8, 0, &m8, &err), 0);
  const kx_motion *others[2] = {&mu, &m8};
  for (int k = 0; k < 2; k++) {
    assert_memory_equal(ma.local_rot_mats, others[k]->local_rot_mats, (size_t)T * 77 * 9 * 4);
    assert_memory_equal(ma.global_rot_mats, others[k]->global_rot_mats, (size_t)T * 77 * 9 * 4);
    assert_memory_equal(ma.posed_joints, others[k]->posed_joints, (size_t)T * 77 * 3 * 4);
    assert_memory_equal(ma.root_positions, others[k]->root_positions, (size_t)T * 3 * 4);
    if (ma.kimodo_local != NULL || others[k]->kimodo_local != NULL)
      assert_memory_equal(ma.kimodo_local, others[k]->kimodo_local, (size_t)T * 77 * 9 * 4);
  }
  /* the globals' local rotations are in their slots (the root's is its global) */
  assert_memory_equal(ma.local_rot_mats, glob, 36);
  kx_motion_free(&ma);
  kx_motion_free(&mu);
  kx_motion_free(&m8);

  put_f32(b_data(&ba, 1), ((size_t)3 * 30 + 7) * 9 + 4, 1.5f); /* frame 3, joint 7 */
  assert_int_equal(b_motion(&ba, 0, &ma, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_VALUES);
  assert_non_null(strstr(err.message, "global_rot_mats[sample 0, frame 3, joint 7"));
  assert_non_null(strstr(err.message, "not a rotation"));
  b_free(&ba);
  b_free(&bu);
  b_free(&b8);
  free(glob);
  free(glob64);
  free(posed);
}

static int teardown(void **state) {
  (void)state;
  free(g_soma_rots);
  g_soma_rots = NULL;
  return 0;
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_reference_examples),
      cmocka_unit_test(test_validation_nan_posed),
      cmocka_unit_test(test_validation_scaled_rotation),
      cmocka_unit_test(test_validation_reflection),
      cmocka_unit_test(test_validation_nan_in_rotation),
      cmocka_unit_test(test_validation_bool),
      cmocka_unit_test(test_validation_extras_and_f8),
      cmocka_unit_test(test_f8_input_and_defaults),
      cmocka_unit_test(test_soma30_given_root_and_local),
      cmocka_unit_test(test_soma30_given_local_and_global),
      cmocka_unit_test(test_soma30_globals_aligned),
  };
  return cmocka_run_group_tests(tests, NULL, teardown);
}
