/* The BONES-SEED G1 CSV reader (csv_bones.c) and the number parser both CSV layouts use
 * (kx_text_number_span, text.h):
 *   - the span parser takes exactly what strtod-based kx_text_number takes, giving the same
 *     double bit for bit (fast path and fallback alike), over edge cases and a million
 *     printed values;
 *   - a BONES-SEED text is told from its header, read at 120 fps (source_fps overrides),
 *     root and hinges in the right units and axes;
 *   - read for the tracker alone (g1_angles_as_read), the file's angles are kept as they are
 *     and the rotations stay within a float32 step of the solved ones;
 *   - read for the tracker alone and nothing else (g1_tracker_only), a BONES-SEED or qpos
 *     CSV's motion holds the root and the angles alone, and the tracker's file of it is the
 *     full motion's, byte for byte;
 *   - header, Frame and unit faults are refused naming line and column;
 *   - exported with csv_layout "bones_seed" and read back, the values return. */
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
#include "export/sink.h"
#include "export/tracker.h"
#include "import/import.h"
#include "import/text.h"
#include "motion/euler_xyz.h"
#include "motion/g1_hinge.h"
#include "motion/rotation.h"
#include "motion/skeleton.h"

/* ---- the number parser ----------------------------------------------------------------- */

static void same_as_strtod(const char *s) {
  double a = 0.0, b = 0.0;
  const int ra = kx_text_number_span(s, strlen(s), &a), rb = kx_text_number(s, &b);
  if (ra != rb)
    fail_msg("\"%s\": span says %d, strtod path %d", s, ra, rb);
  if (ra == 0 && memcmp(&a, &b, sizeof a) != 0)
    fail_msg("\"%s\": span %.17g, strtod %.17g", s, a, b);
  /* as a field of a row, text after it (kx_text_decimal's two-word path needs 18 bytes) */
  char row[160];
  const size_t n = strlen(s);
  assert_true(n + 40 < sizeof row);
  snprintf(row, sizeof row, "%s,12345678901234567890,7", s);
  double c = 0.0;
  const char *end = kx_text_decimal(row, row + strlen(row), &c);
  if ((end == row + n) != (rb == 0))
    fail_msg("\"%s\" in a row: ends at %td, strtod path says %d", s, end ? end - row : -1, rb);
  if (rb == 0 && memcmp(&c, &b, sizeof c) != 0)
    fail_msg("\"%s\" in a row: %.17g, strtod %.17g", s, c, b);
  /* and the field's bytes alone (in a buffer no longer, so a read past them is seen by ASan) */
  char *own = malloc(n ? n : 1);
  memcpy(own, s, n);
  end = kx_text_decimal(own, own + n, &c);
  if (n > 0 && (end == own + n) != (rb == 0))
    fail_msg("\"%s\" alone: ends at %td, strtod path says %d", s, end ? end - own : -1, rb);
  if (rb == 0 && memcmp(&c, &b, sizeof c) != 0)
    fail_msg("\"%s\" alone: %.17g, strtod %.17g", s, c, b);
  free(own);
}

static void test_number_edges(void **state) {
  (void)state;
  static const char *const cases[] = {
      "0", "-0", "+0", "0.0", "-0.0", "00012", "1.", ".5", "-.5", "+.5", "1e5", "1E+05", "1e-5",
      "2.5e-3", "123456789", "-78.5094857", "0.000000001", "1e22", "1e23", "9e-22", "1e-23",
      "9007199254740992", "9007199254740993", "12345678901234567890", "1234567890123456789012345",
      "0.1234567890123456789", "1e308", "1e309", "1e-400", "4.9e-324", "2.2250738585072014e-308",
      "179.999999", "-0e7", "100000000000000000000e-3", "1234567.12345678", "-1234567.12345678",
      "12345678.1", "1.123456789", "-0.00000001", "5.", "5.e3", "7", "-7", "1.5E2", "0.99999999",
      "9999999.99999999", "0.718285323", "-0.000123456789", "1234.1234567812345678",
      "123.1234567812345678", "1.1234567812345678", "0.12345678901234567", "9007.19925474099",
      "9007.199254740993", "-1234567.", "0.0000000000000001234",
      /* refused by both */
      "", "-", "+", ".", "e5", "1e", "1e+", "--1", "+-1", "1-", "1..2", "1.2.3", "0x10", "inf",
      "-inf", "nan", "NaN", "1e5x", "1,2", " 1", "1 ", "1d5", "١"};
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) same_as_strtod(cases[i]);
  double v;
  assert_int_equal(kx_text_number_span("12", 1, &v), 0); /* only the n bytes count */
  assert_true(v == 1.0);
  assert_int_equal(kx_text_number_span("-0", 2, &v), 0);
  assert_true(v == 0.0 && signbit(v));
}

static void test_number_printed_values(void **state) {
  (void)state;
  static const char *const fmts[] = {"%.9g", "%.17g", "%.6f", "%.18e", "%.3e", "%g"};
  uint64_t x = 88172645463325252ull;
  char s[64];
  for (int i = 0; i < 1000000; i++) {
    x ^= x << 13, x ^= x >> 7, x ^= x << 17;
    const double mant = (double)(x >> 11) / 9007199254740992.0 - 0.5;
    const double v = mant * pow(10.0, (double)((int)(x % 19) - 9));
    snprintf(s, sizeof s, fmts[i % 6], v);
    same_as_strtod(s);
  }
}

/* ---- the reader ---------------------------------------------------------------------- */

static char *header(void) {
  static char h[2048];
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  size_t n = 0;
  for (int c = 0; c < KX_BONES_ROOT_COLUMNS; c++)
    n += (size_t)snprintf(h + n, sizeof h - n, "%s,", kx_bones_csv_root_columns[c]);
  for (int i = 0; i < KX_G1_HINGES; i++)
    n += (size_t)snprintf(h + n, sizeof h - n, "%s_dof%s", s->hinges[i].mujoco_joint,
                          i + 1 < KX_G1_HINGES ? "," : "\n");
  return h;
}

/* T rows: root (10 + t, -20, 78) cm, Euler (5, -10, 30 + t) degrees, hinge i at i - 14
 * degrees (t == bad_frame: Frame 7 instead of t; rz2: frame 2's root_rotateZ text) */
static char *bones_text(int T, int bad_frame, const char *rz2) {
  size_t cap = 4096 + (size_t)T * 512, n = 0;
  char *s = malloc(cap);
  n += (size_t)snprintf(s, cap, "%s", header());
  for (int t = 0; t < T; t++) {
    char rz[32];
    snprintf(rz, sizeof rz, "%d", 30 + t);
    n += (size_t)snprintf(s + n, cap - n, "%d,%d,-20,78,5,-10,%s", t == bad_frame ? 7 : t, 10 + t,
                          t == 2 && rz2 ? rz2 : rz);
    for (int i = 0; i < KX_G1_HINGES; i++) n += (size_t)snprintf(s + n, cap - n, ",%d", i - 14);
    s[n++] = '\n';
  }
  s[n] = 0;
  return s;
}

static void expect_fail(const char *text, const char *needle) {
  kx_imported im;
  kx_error err;
  kx_import_options o = {0};
  assert_int_equal(kx_import_csv(text, strlen(text), &o, &im, &err), -1);
  if (!strstr(err.message, needle))
    fail_msg("want '%s' in: %s", needle, err.message);
}

static void test_read(void **state) {
  (void)state;
  char *text = bones_text(9, -1, NULL);
  kx_imported im;
  kx_error err;
  kx_import_options o = {0};
  if (kx_import_csv(text, strlen(text), &o, &im, &err) != 0)
    fail_msg("%s", err.message);
  const kx_motion *m = &im.motions[0];
  assert_int_equal(m->T, 9);
  assert_true(m->fps == 120.0);
  const kx_g1_frames *g1 = kx_g1_frames_get();
  for (int t = 0; t < 9; t++) {
    /* root: K · root_positions is the file's position in metres */
    const float *r = m->root_positions + t * 3;
    const double p[3] = {(10 + t) / 100.0, -0.2, 0.78};
    for (int c = 0; c < 3; c++) {
      const double kp = g1->K[c * 3] * r[0] + g1->K[c * 3 + 1] * r[1] + g1->K[c * 3 + 2] * r[2];
      assert_true(fabs(kp - p[c]) < 1e-6);
    }
    /* pelvis: K · G · Kᵀ is the file's Euler rotation */
    double G[9], KG[9], Rm[9], want[9];
    kx_mat3_from_f32(m->global_rot_mats + (size_t)t * m->J * 9, G);
    kx_mat3_mul(g1->K, G, KG);
    kx_mat3_mul_nt(KG, g1->K, Rm);
    const double e[3] = {5, -10, 30 + t};
    kx_euler_xyz_deg_to_mat3(e, want);
    for (int i = 0; i < 9; i++) assert_true(fabs(Rm[i] - want[i]) < 1e-6);
    /* hinges: the local rotation's angle under the default rule is the file's, in radians */
    for (int i = 0; i < KX_G1_HINGES; i++) {
      const kx_g1_hinge_frame *h = &g1->h[i];
      const double a = kx_g1_hinge_angle_of(
          h, m->local_rot_mats + ((size_t)t * m->J + h->joint) * 9, KX_G1_RULE_KIMODO);
      assert_true(fabs(a - (i - 14) * M_PI / 180.0) < 1e-6);
    }
  }
  kx_imported_free(&im);
  o.source_fps = 50.0;
  assert_int_equal(kx_import_csv(text, strlen(text), &o, &im, &err), 0);
  assert_true(im.motions[0].fps == 50.0);
  kx_imported_free(&im);
  free(text);
}

/* g1_angles_as_read (convert --to tracker alone): the motion keeps the file's angles as
 * hinge_angles (exactly, in radians), its hinge rotations within a float32 step of the
 * solved ones, its root bit for bit; under both rules. */
static void test_angles_as_read(void **state) {
  (void)state;
  char *text = bones_text(9, -1, NULL);
  for (int r = 0; r < 2; r++) {
    kx_imported solved, read;
    kx_error err;
    kx_import_options o = {.g1_rule = r ? KX_G1_RULE_EXACT : KX_G1_RULE_KIMODO};
    assert_int_equal(kx_import_csv(text, strlen(text), &o, &solved, &err), 0);
    o.g1_angles_as_read = 1;
    assert_int_equal(kx_import_csv(text, strlen(text), &o, &read, &err), 0);
    const kx_motion *a = &solved.motions[0], *b = &read.motions[0];
    assert_non_null(b->hinge_angles);
    assert_int_equal(b->hinge_rule, (int)o.g1_rule);
    const size_t n = (size_t)a->T * (size_t)a->J * 9;
    for (size_t k = 0; k < n; k++)
      assert_true(fabsf(a->local_rot_mats[k] - b->local_rot_mats[k]) < 1e-6f);
    assert_memory_equal(a->root_positions, b->root_positions, sizeof(float) * 3 * (size_t)a->T);
    for (int t = 0; t < a->T; t++)
      assert_memory_equal(a->global_rot_mats + (size_t)t * a->J * 9,
                          b->global_rot_mats + (size_t)t * b->J * 9, sizeof(float) * 9);
    for (int t = 0; t < b->T; t++)
      for (int i = 0; i < KX_G1_HINGES; i++) {
        const double want = (i - 14) * (M_PI / 180.0), got = b->hinge_angles[t * KX_G1_HINGES + i];
        assert_true(got == want);
        assert_true(fabs(a->hinge_angles[t * KX_G1_HINGES + i] - want) < 2e-7);
      }
    kx_imported_free(&solved);
    kx_imported_free(&read);
  }
  free(text);
}

/* The tracker's file of m (tracker_fps 50, g1_projection under rule) into *out. */
static int tracker_bytes(const kx_motion *m, kx_g1_rule rule, kx_mem_sink *out, kx_error *err) {
  kx_option_set o;
  kx_options_init(&o);
  if (kx_options_set_choice(&o, "g1_projection", rule == KX_G1_RULE_EXACT ? "exact" : "kimodo",
                            err) != 0)
    return -1;
  kx_mem_sink_init(out);
  return kx_export_tracker(m, &o, &out->base, err);
}

/* T rows of a G1 qpos CSV (no header): root (0.1 + 0.01 t, -0.2, 0.78) m, a turn about z,
 * hinge i at (i - 14) / 50 rad. */
static char *qpos_text(int T) {
  size_t cap = (size_t)T * 512 + 1, n = 0;
  char *s = malloc(cap);
  for (int t = 0; t < T; t++) {
    const double a = 0.05 * t;
    n += (size_t)snprintf(s + n, cap - n, "%.9g,-0.2,0.78,%.9g,0,0,%.9g", 0.1 + 0.01 * t, cos(a),
                          sin(a));
    for (int i = 0; i < KX_G1_HINGES; i++)
      n += (size_t)snprintf(s + n, cap - n, ",%.9g", (i - 14) / 50.0);
    s[n++] = '\n';
  }
  s[n] = 0;
  return s;
}

/* g1_tracker_only (convert --to tracker alone, nothing resampled): the motion keeps the root
 * and the angles alone (angles_only, no joint rotations), the same angles and root as the
 * full read, and the tracker's file from it is byte-identical to the full motion's; a
 * tracker under the other rule refuses it. */
static void test_tracker_only(void **state) {
  (void)state;
  for (int r = 0; r < 4; r++) { /* both rules, on BONES-SEED's layout and on the qpos one */
    char *text = r < 2 ? bones_text(40, -1, NULL) : qpos_text(40);
    kx_imported full, lean;
    kx_error err;
    const kx_g1_rule rule = r % 2 ? KX_G1_RULE_EXACT : KX_G1_RULE_KIMODO;
    kx_import_options o = {.g1_rule = rule, .g1_angles_as_read = 1};
    assert_int_equal(kx_import_csv(text, strlen(text), &o, &full, &err), 0);
    o.g1_tracker_only = 1;
    assert_int_equal(kx_import_csv(text, strlen(text), &o, &lean, &err), 0);
    const kx_motion *a = &full.motions[0], *b = &lean.motions[0];
    assert_int_equal(b->angles_only, 1);
    assert_int_equal(a->angles_only, 0);
    assert_null(b->local_rot_mats);
    assert_null(b->global_rot_mats);
    assert_int_equal(b->T, a->T);
    assert_true(b->fps == a->fps);
    assert_memory_equal(a->hinge_angles, b->hinge_angles,
                        sizeof(double) * KX_G1_HINGES * (size_t)a->T);
    assert_memory_equal(a->root_positions, b->root_positions, sizeof(float) * 3 * (size_t)a->T);
    for (int t = 0; t < a->T; t++)
      assert_memory_equal(a->global_rot_mats + (size_t)t * a->J * 9, b->root_rot_mats + t * 9,
                          sizeof(float) * 9);
    kx_mem_sink fa, fb;
    if (tracker_bytes(a, rule, &fa, &err) != 0 || tracker_bytes(b, rule, &fb, &err) != 0)
      fail_msg("%s", err.message);
    assert_true(fa.len > 1000);
    assert_int_equal(fa.len, fb.len);
    assert_memory_equal(fa.data, fb.data, fa.len);
    kx_mem_sink_release(&fa);
    kx_mem_sink_release(&fb);
    kx_mem_sink other;
    assert_int_equal(tracker_bytes(b,
                                   rule == KX_G1_RULE_EXACT ? KX_G1_RULE_KIMODO : KX_G1_RULE_EXACT,
                                   &other, &err),
                     -1);
    assert_non_null(strstr(err.message, "g1_projection"));
    kx_mem_sink_release(&other);
    kx_imported_free(&full);
    kx_imported_free(&lean);
    free(text);
  }
}

static void test_refused(void **state) {
  (void)state;
  char *text = bones_text(4, 2, NULL);
  expect_fail(text, "line 4, column 1 (Frame): 7 where frame 2 is due");
  free(text);
  text = bones_text(4, -1, NULL);
  char *p = strstr(text, "left_knee_joint_dof");
  p[0] = 'L';
  expect_fail(text, "line 1, column 11: \"Left_knee_joint_dof\"");
  free(text);
  text = bones_text(4, -1, "-3e3");
  expect_fail(text, "line 4, column 7 (root_rotateZ): -3000 is past a full turn");
  free(text);
  text = bones_text(4, -1, "0x1e");
  expect_fail(text, "line 4, column 7 (root_rotateZ): not a finite number");
  free(text);
  char only[2100];
  snprintf(only, sizeof only, "%s", header());
  expect_fail(only, "no rows after the BONES-SEED header");
  snprintf(only, sizeof only, "Frame,root_translateX\n0,1\n");
  expect_fail(only, "line 1: 2 columns");
}

/* The writer, then the reader: the same numbers back (within float32 of the motion). */
static void test_write_read_back(void **state) {
  (void)state;
  char *text = bones_text(6, -1, NULL);
  kx_imported im, back;
  kx_error err;
  kx_import_options o = {0};
  assert_int_equal(kx_import_csv(text, strlen(text), &o, &im, &err), 0);
  kx_option_set opts;
  kx_options_init(&opts);
  assert_int_equal(kx_options_set_choice(&opts, "csv_layout", "bones_seed", &err), 0);
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  if (kx_export_qpos_csv(&im.motions[0], &opts, &ms.base, &err) != 0)
    fail_msg("%s", err.message);
  assert_true(ms.len > strlen(header()));
  assert_memory_equal(ms.data, header(), strlen(header()));
  assert_int_equal(kx_import_csv((const char *)ms.data, ms.len, &o, &back, &err), 0);
  assert_int_equal(back.motions[0].T, 6);
  const size_t n = (size_t)6 * im.motions[0].J * 9;
  for (size_t i = 0; i < n; i++)
    assert_true(fabsf(back.motions[0].local_rot_mats[i] - im.motions[0].local_rot_mats[i]) < 1e-6f);
  for (size_t i = 0; i < 18; i++)
    assert_true(fabsf(back.motions[0].root_positions[i] - im.motions[0].root_positions[i]) < 1e-6f);
  /* frame 3's line: "3," then the file's values to 9 digits */
  const char *l3 = strstr((const char *)ms.data, "\n3,");
  assert_non_null(l3);
  double v[36];
  const char *q = l3 + 1;
  for (int c = 0; c < 36; c++) {
    char *e;
    v[c] = strtod(q, &e);
    q = e + 1;
  }
  const double want[7] = {3, 13, -20, 78, 5, -10, 33};
  for (int c = 0; c < 7; c++) assert_true(fabs(v[c] - want[c]) < 1e-5);
  for (int i = 0; i < KX_G1_HINGES; i++) assert_true(fabs(v[7 + i] - (i - 14)) < 1e-5);
  kx_mem_sink_release(&ms);
  kx_imported_free(&im);
  kx_imported_free(&back);
  free(text);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_number_edges),
      cmocka_unit_test(test_number_printed_values),
      cmocka_unit_test(test_read),
      cmocka_unit_test(test_angles_as_read),
      cmocka_unit_test(test_refused),
      cmocka_unit_test(test_tracker_only),
      cmocka_unit_test(test_write_read_back),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
