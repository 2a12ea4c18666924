/* G1 MuJoCo qpos CSV → motion on g1skel34: 36 columns (root position, root quaternion, the
 * 29 hinge angles in MJCF order), with or without a header row; no frame rate in the file
 * (30 Hz unless source_fps says otherwise). A first line starting with "Frame" is
 * BONES-SEED's layout, read by csv_bones.c.
 *   root_positions = Kᵀ p; root local rotation Kᵀ R(q) K;
 *   hinge joints: the rotation on the hinge whose angle under g1_projection's rule is the
 *   file's (kx_g1_hinge_rotation), so CSV → motion → CSV gives the file back; or, with
 *   csv_rebuild kimodo, Kimodo's qpos_to_motion_dict as it is (g1_hinge.h);
 *   every other joint the identity (Kimodo's template); with g1_tracker_only only the root
 *   and the hinge angles (kx_motion.angles_only). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "motion/g1_hinge.h"
#include "import/readers.h"
#include "export/qpos_csv.h"
#include "motion/rotation.h"
#include "import/text.h"

/* One line's 36 numbers; 0, 1 when it is a header (first field not a number), -1 error. */
/* A header row names columns: every field a name (a letter or '_' first, and no inf or
 * nan), so a first data row with one bad value is an error, not a header taken away. */
static int is_header(const char *s, const char *e) {
  int fields = 0;
  for (const char *p = s; p <= e;) {
    const char *q = p;
    while (q < e && *q != ',') q++;
    while (p < q && (*p == ' ' || *p == '\t')) p++;
    const size_t n = (size_t)(q - p);
    if (n == 0 || !((*p >= 'a' && *p <= 'z') || (*p >= 'A' && *p <= 'Z') || *p == '_') ||
        (n >= 3 && (strncasecmp(p, "inf", 3) == 0 || strncasecmp(p, "nan", 3) == 0)))
      return 0;
    fields++;
    p = q + 1;
  }
  return fields == KX_QPOS_COLUMNS;
}

static int parse_row(const char *s, const char *e, int line, int allow_header, double *row,
                     kx_error *err) {
  int col = 0;
  const char *p = s;
  for (;;) {
    if (col < KX_QPOS_COLUMNS) { /* the usual field, a bare decimal and its comma */
      const char *d = kx_text_decimal(p, e, &row[col]);
      if (d != NULL && d - p < 64 && (d == e || *d == ',')) {
        col++;
        if (d == e)
          break;
        p = d + 1;
        continue;
      }
    }
    const char *q = p;
    while (q < e && *q != ',') q++;
    size_t n = (size_t)(q - p);
    while (n > 0 && (p[0] == ' ' || p[0] == '\t')) p++, n--;
    while (n > 0 && (p[n - 1] == ' ' || p[n - 1] == '\t' || p[n - 1] == '\r')) n--;
    if (col >= KX_QPOS_COLUMNS)
      return kx_fail(err, KX_E_BAD_SHAPE, "line %d: more than %d columns", line, KX_QPOS_COLUMNS);
    double v = 0.0;
    if (n == 0 || n >= 64 || kx_text_number_span(p, n, &v) != 0) {
      if (allow_header && is_header(s, e))
        return 1;
      return kx_fail(err, KX_E_BAD_VALUES, "line %d, column %d: not a finite number", line,
                     col + 1);
    }
    row[col++] = v;
    if (q >= e)
      break;
    p = q + 1;
  }
  if (col != KX_QPOS_COLUMNS)
    return kx_fail(err, KX_E_BAD_SHAPE, "line %d: %d columns, a G1 qpos row has %d", line, col,
                   KX_QPOS_COLUMNS);
  return 0;
}

/* The first line's first field is "Frame" (BONES-SEED's header). */
static int is_bones_seed(const char *text, size_t len) {
  size_t i = 0;
  while (i < len && (text[i] == ' ' || text[i] == '\t')) i++;
  if (len - i < 5 || memcmp(text + i, "Frame", 5) != 0)
    return 0;
  for (i += 5; i < len && (text[i] == ' ' || text[i] == '\t' || text[i] == '\r'); i++) {
  }
  return i == len || text[i] == ',' || text[i] == '\n';
}


/* A row's local rotations [J,3,3] (lean: the root's [3,3] alone), root [3] and hinge angles
 * [29] (NULL with csv_rebuild kimodo); -1 when its root quaternion is zero. */
static int frame_motion(const kx_g1_frames *g1, const kx_import_options *o, int J,
                        const double row[KX_QPOS_COLUMNS], float *L, float *root, double *ang) {
  const double *K = g1->K;
  double Kt[9], pk[3];
  kx_mat3_transpose(K, Kt);
  kx_mat3_vec(Kt, row, pk);
  for (int c = 0; c < 3; c++) root[c] = (float)pk[c];
  double q4[4], Rm[9], KtR[9], Lr[9];
  if (o->csv_xyzw) {
    q4[0] = row[6], q4[1] = row[3], q4[2] = row[4], q4[3] = row[5];
  } else {
    memcpy(q4, row + 3, sizeof q4);
  }
  if (!(q4[0] * q4[0] + q4[1] * q4[1] + q4[2] * q4[2] + q4[3] * q4[3] > 1e-12))
    return -1;
  kx_quat_to_mat3(q4, Rm);
  kx_mat3_mul_tn(K, Rm, KtR);
  kx_mat3_mul(KtR, K, Lr);
  kx_mat3_to_f32(Lr, L);
  if (kx_import_g1_lean(o)) {
    kx_g1_hinge_angles_near(g1, row + 7, o->g1_rule, ang);
    return 0;
  }
  static const float I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  for (int j = 1; j < J; j++) memcpy(L + (size_t)j * 9, I, sizeof I);
  if (o->csv_rebuild != KX_CSV_REBUILD_KIMODO && o->g1_angles_as_read) {
    kx_g1_hinges_near(g1, row + 7, o->g1_rule, L, ang);
    return 0;
  }
  for (int i = 0; i < KX_G1_HINGES; i++) {
    const kx_g1_hinge_frame *h = &g1->h[i];
    float *Lj = L + (size_t)h->joint * 9;
    if (o->csv_rebuild == KX_CSV_REBUILD_KIMODO)
      kx_g1_hinge_rotation_kimodo_reader(h, row[7 + i], Lj);
    else
      ang[i] = kx_g1_hinge_rotation(h, row[7 + i], o->g1_rule, Lj);
  }
  return 0;
}

int kx_import_csv(const char *text, size_t len, const kx_import_options *o, kx_imported *out,
                  kx_error *err) {
  memset(out, 0, sizeof *out); /* nothing reserved yet (kx_import_reserve) */
  if (is_bones_seed(text, len))
    return kx_import_csv_bones(text, len, o, out, err);
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  const int J = s->num_joints;
  const kx_g1_frames *g1 = kx_g1_frames_get();
  /* rows: count the lines first, so memory follows the text */
  size_t lines = 1;
  for (const char *c = text, *end = text + len;
       c < end && (c = memchr(c, '\n', (size_t)(end - c))) != NULL; c++)
    lines++;
  /* a row is at least 36 one-digit values and 35 commas */
  if (lines > len / (2 * KX_QPOS_COLUMNS - 1) + 1)
    lines = len / (2 * KX_QPOS_COLUMNS - 1) + 1;
  if (lines > KX_IMPORT_MAX_FRAMES + 1)
    return kx_fail(err, KX_E_TOO_LARGE, "%zu lines, at most %d frames", lines,
                   KX_IMPORT_MAX_FRAMES);
  kx_g1_rowbuf rb;
  int rc = -1, T = 0, line = 0, r;
  if (kx_g1_rowbuf_alloc(&rb, o, lines, "rows", out, err) != 0)
    goto done;
  const char *p = text, *end = text + len, *s0, *e;
  while ((r = kx_text_next_line(&p, end, KX_IMPORT_MAX_LINE, &line, &s0, &e, err)) == 1) {
    double row[KX_QPOS_COLUMNS];
    r = parse_row(s0, e, line, T == 0 && line == 1, row, err);
    if (r < 0)
      goto done;
    if (r == 1)
      continue;               /* the header */
    if ((size_t)T >= lines) { /* cannot happen: each row took 71 bytes or more */
      kx_fail(err, KX_E_INTERNAL, "line %d: more rows than the text can hold", line);
      goto done;
    }
    if (frame_motion(g1, o, J, row, rb.local + (size_t)T * rb.Jl * 9, rb.root + (size_t)T * 3,
                     rb.ang ? rb.ang + (size_t)T * KX_G1_HINGES : NULL) != 0) {
      kx_fail(err, KX_E_BAD_VALUES, "line %d: root quaternion is zero", line);
      goto done;
    }
    T++;
  }
  if (r < 0)
    goto done;
  if (T == 0) {
    kx_fail(err, KX_E_BAD_SHAPE, "no rows");
    goto done;
  }
  const double fps = o->source_fps > 0 ? o->source_fps : 30.0;
  rc = kx_import_g1_rows(o, T, fps, &rb.local, &rb.root, &rb.ang, out, err);
done:
  kx_g1_rowbuf_free(&rb);
  return rc;
}
