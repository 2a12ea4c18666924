/* BONES-SEED G1 CSV → motion on g1skel34 (the layout export/qpos_csv.c writes with csv_layout
 * "bones_seed": Frame, root position in centimetres, root orientation as extrinsic X-Y-Z
 * Euler degrees, 29 hinge angles in degrees, MJCF order), at 120 fps unless source_fps says otherwise. kx_import_csv
 * hands over a file whose first line starts with "Frame".
 *   Checked: the header, name for name; every row's 36 finite decimals; Frame 0, 1, 2, ...;
 *   angles within a full turn and the root within 10 km (a file in other units); each
 *   failure names its line and column.
 *   root_positions = Kᵀ p / 100; root local rotation Kᵀ Rz Ry Rx K; hinges as the Kimodo
 *   layout's (kx_g1_hinge_rotation under g1_projection, or csv_rebuild kimodo), in radians;
 *   with g1_tracker_only only the root and the angles (kx_motion.angles_only). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "export/qpos_csv.h"
#include "import/input_budget.h"
#include "import/readers.h"
#include "import/text.h"
#include "motion/euler_xyz.h"
#include "motion/g1_hinge.h"
#include "motion/rotation.h"

#define BONES_FPS 120.0
#define NAME_MAX_SHOWN 40

static int is_blank(char c) { return c == ' ' || c == '\t' || c == '\r'; }

/* [*p, *q) trimmed of blanks: the field that starts at s and ends before the next ',' or e */
static const char *field(const char *s, const char *e, const char **p, const char **q) {
  const char *end = s;
  while (end < e && *end != ',') end++; /* short fields: no memchr call */
  const char *a = s, *b = end;
  while (a < b && is_blank(*a)) a++;
  while (b > a && is_blank(b[-1])) b--;
  *p = a;
  *q = b;
  return end;
}

static void column_name(const kx_skeleton *s, int c, char *out, size_t cap) {
  if (c < KX_BONES_ROOT_COLUMNS)
    snprintf(out, cap, "%s", kx_bones_csv_root_columns[c]);
  else
    snprintf(out, cap, "%s%s", s->hinges[c - KX_BONES_ROOT_COLUMNS].mujoco_joint,
             KX_BONES_DOF_SUFFIX);
}

/* What a header field held, for a message: printable ASCII, at most NAME_MAX_SHOWN bytes. */
static void shown(const char *p, const char *q, char *out) {
  size_t n = 0;
  for (; p < q && n < NAME_MAX_SHOWN; p++) out[n++] = (*p >= 0x20 && *p < 0x7f) ? *p : '?';
  if (p < q)
    out[n++] = '.', out[n++] = '.', out[n++] = '.';
  out[n] = 0;
}

static int check_header(const kx_skeleton *s, const char *line, const char *e, kx_error *err) {
  int c = 0;
  for (const char *f = line;; c++) {
    const char *p, *q;
    const char *next = field(f, e, &p, &q);
    char want[64], got[NAME_MAX_SHOWN + 4];
    if (c >= KX_QPOS_COLUMNS)
      return kx_fail(err, KX_E_BAD_REQUEST,
                     "line 1: more than %d columns; a BONES-SEED G1 CSV has Frame, six root "
                     "columns and the 29 <joint>_dof",
                     KX_QPOS_COLUMNS);
    column_name(s, c, want, sizeof want);
    if ((size_t)(q - p) != strlen(want) || memcmp(p, want, strlen(want)) != 0) {
      shown(p, q, got);
      return kx_fail(err, KX_E_BAD_REQUEST,
                     "line 1, column %d: \"%s\" where a BONES-SEED G1 CSV header has \"%s\"", c + 1,
                     got, want);
    }
    if (next >= e)
      break;
    f = next + 1;
  }
  if (c + 1 != KX_QPOS_COLUMNS) {
    char want[64];
    column_name(s, c + 1, want, sizeof want);
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "line 1: %d columns, a BONES-SEED G1 CSV header has %d (\"%s\" and on "
                   "missing)",
                   c + 1, KX_QPOS_COLUMNS, want);
  }
  return 0;
}

/* One row's 36 numbers, then Frame and the units checked. */
static int parse_row(const kx_skeleton *s, const char *line, const char *e, int lno, int frame,
                     double row[KX_QPOS_COLUMNS], kx_error *err) {
  char name[64];
  const char *f; /* the usual fields, bare decimals and commas, in one pass */
  int c = kx_text_decimal_row(line, e, row, KX_QPOS_COLUMNS, &f);
  if (f == NULL)
    c--; /* the last field read ended the line */
  for (; f != NULL; c++) {
    if (c >= KX_QPOS_COLUMNS)
      return kx_fail(err, KX_E_BAD_SHAPE, "line %d: more than %d columns", lno, KX_QPOS_COLUMNS);
    /* from the field the row pass stopped at, one by one: a bare decimal first */
    const char *next = kx_text_decimal(f, e, &row[c]);
    if (next != NULL && (next == e || *next == ',')) {
      if (next == e)
        break;
      f = next + 1;
      continue;
    }
    const char *p, *q; /* blanks around it, or not a number: as a trimmed field */
    next = field(f, e, &p, &q);
    if (kx_text_number_span(p, (size_t)(q - p), &row[c]) != 0) {
      column_name(s, c, name, sizeof name);
      return kx_fail(err, KX_E_BAD_VALUES, "line %d, column %d (%s): not a finite number", lno,
                     c + 1, name);
    }
    if (next >= e)
      break;
    f = next + 1;
  }
  if (c + 1 != KX_QPOS_COLUMNS)
    return kx_fail(err, KX_E_BAD_SHAPE, "line %d: %d columns, a BONES-SEED G1 row has %d", lno,
                   c + 1, KX_QPOS_COLUMNS);
  if (row[0] != (double)frame)
    return kx_fail(err, KX_E_BAD_VALUES,
                   "line %d, column 1 (Frame): %.17g where frame %d is due (Frame counts 0, 1, "
                   "2, ... a row each)",
                   lno, row[0], frame);
  for (c = 1; c < KX_QPOS_COLUMNS; c++) {
    const int cm = c < 4;
    const double lim = cm ? KX_BONES_MAX_CM : KX_BONES_MAX_DEGREES;
    if (fabs(row[c]) <= lim)
      continue;
    column_name(s, c, name, sizeof name);
    return cm ? kx_fail(err, KX_E_BAD_VALUES,
                        "line %d, column %d (%s): %.9g cm, over 10 km from the origin "
                        "(BONES-SEED root positions are centimetres)",
                        lno, c + 1, name, row[c])
              : kx_fail(err, KX_E_BAD_VALUES,
                        "line %d, column %d (%s): %.9g is past a full turn (BONES-SEED angles "
                        "are degrees, within +-%g)",
                        lno, c + 1, name, row[c], KX_BONES_MAX_DEGREES);
  }
  return 0;
}


/* Frame's root [3] and root local rotation [3,3] from a checked row, its hinge angles in
 * radians into theta. */
static void frame_root(const kx_g1_frames *g1, const double row[KX_QPOS_COLUMNS], float *Lroot,
                       float *root, double theta[KX_G1_HINGES]) {
  const double p[3] = {row[1] / 100.0, row[2] / 100.0, row[3] / 100.0};
  const double *K = g1->K;
  for (int r = 0; r < 3; r++) /* Kᵀ p */
    root[r] = (float)(K[r] * p[0] + K[3 + r] * p[1] + K[6 + r] * p[2]);
  double R[9], KtR[9], Lr[9];
  kx_euler_xyz_deg_to_mat3(row + 4, R);
  kx_mat3_mul_tn(g1->K, R, KtR);
  kx_mat3_mul(KtR, g1->K, Lr);
  kx_mat3_to_f32(Lr, Lroot);
  for (int i = 0; i < KX_G1_HINGES; i++) theta[i] = row[KX_BONES_ROOT_COLUMNS + i] * (M_PI / 180.0);
}

/* Frame's local rotations [J,3,3], root [3] and hinge angles [29] (kx_motion.hinge_angles;
 * NULL with csv_rebuild kimodo) from a checked row; lean, the root's
 * rotation [3,3] and the angles alone. */
static void frame_motion(const kx_g1_frames *g1, const kx_import_options *o, int J,
                         const double row[KX_QPOS_COLUMNS], float *L, float *root, double *ang) {
  static const float I[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  double theta[KX_G1_HINGES];
  frame_root(g1, row, L, root, theta);
  if (kx_import_g1_lean(o)) { /* only what the tracker reads: L is the root's alone */
    kx_g1_hinge_angles_near(g1, theta, o->g1_rule, ang);
    return;
  }
  for (int j = 1; j < J; j++) memcpy(L + (size_t)j * 9, I, sizeof I);
  if (o->csv_rebuild != KX_CSV_REBUILD_KIMODO && o->g1_angles_as_read) {
    kx_g1_hinges_near(g1, theta, o->g1_rule, L, ang);
    return;
  }
  for (int i = 0; i < KX_G1_HINGES; i++) {
    const kx_g1_hinge_frame *h = &g1->h[i];
    float *Lj = L + (size_t)h->joint * 9;
    if (o->csv_rebuild == KX_CSV_REBUILD_KIMODO)
      kx_g1_hinge_rotation_kimodo_reader(h, theta[i], Lj);
    else
      ang[i] = kx_g1_hinge_rotation(h, theta[i], o->g1_rule, Lj);
  }
}

int kx_import_csv_bones(const char *text, size_t len, const kx_import_options *o, kx_imported *out,
                        kx_error *err) {
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  const int J = s->num_joints;
  const kx_g1_frames *g1 = kx_g1_frames_get();
  const char *p = text, *end = text + len;
  const char *e = memchr(p, '\n', len);
  if (!e)
    e = end;
  if ((size_t)(e - p) > KX_IMPORT_MAX_LINE)
    return kx_fail(err, KX_E_TOO_LARGE, "line 1: longer than %u bytes", KX_IMPORT_MAX_LINE);
  if (check_header(s, p, e, err) != 0)
    return -1;
  /* rows: at most one a line, and each at least 36 one-digit values and 35 commas */
  size_t lines = 0;
  for (const char *c = e; c < end && (c = memchr(c, '\n', (size_t)(end - c))) != NULL; c++) lines++;
  if (lines > len / (2 * KX_QPOS_COLUMNS - 1) + 1)
    lines = len / (2 * KX_QPOS_COLUMNS - 1) + 1;
  if (lines > KX_IMPORT_MAX_FRAMES)
    return kx_fail(err, KX_E_TOO_LARGE, "%zu lines, at most %d frames", lines,
                   KX_IMPORT_MAX_FRAMES);
  kx_g1_rowbuf rb;
  int rc = -1, T = 0, lno = 1, r;
  if (kx_g1_rowbuf_alloc(&rb, o, lines + 1, "rows", out, err) != 0)
    goto done;
  const char *s0;
  p = e + 1;
  while ((r = kx_text_next_line(&p, end, KX_IMPORT_MAX_LINE, &lno, &s0, &e, err)) == 1) {
    double row[KX_QPOS_COLUMNS];
    if (parse_row(s, s0, e, lno, T, row, err) != 0)
      goto done;
    if ((size_t)T > lines) { /* cannot happen: each row took 71 bytes or more */
      kx_fail(err, KX_E_INTERNAL, "line %d: more rows than the text can hold", lno);
      goto done;
    }
    frame_motion(g1, o, J, row, rb.local + (size_t)T * rb.Jl * 9, rb.root + (size_t)T * 3,
                 rb.ang ? rb.ang + (size_t)T * KX_G1_HINGES : NULL);
    T++;
  }
  if (r < 0)
    goto done;
  if (T == 0) {
    kx_fail(err, KX_E_BAD_SHAPE, "no rows after the BONES-SEED header");
    goto done;
  }
  const double fps = o->source_fps > 0 ? o->source_fps : BONES_FPS;
  rc = kx_import_g1_rows(o, T, fps, &rb.local, &rb.root, &rb.ang, out, err);
done:
  kx_g1_rowbuf_free(&rb);
  return rc;
}
