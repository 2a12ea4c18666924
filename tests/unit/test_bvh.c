/* BVH exporter: number formatting, the text against the numpy reference
 * (tests/tools/kimodo_bvh_ref.py → tests/data/reference/bvh/), our own BVH forward
 * kinematics against the motion's posed_joints, gimbal-lock round trips, error paths. */
#include <errno.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <cmocka.h>

#include "request.h"
#include "export/formats.h"
#include "motion/motion.h"
#include "import/npz_read.h"
#include "export/numfmt.h"
#include "motion/rotation.h"
#include "motion/skeleton.h"
#include "testutil.h"

static const char *const soma_examples[] = {
    "soma-01_single_text_prompt",
    "soma-03_full_body_keyframes",
    "soma-05_root_path",
    "soma-07_mixed_constraints",
};
#define N_EXAMPLES (sizeof soma_examples / sizeof soma_examples[0])
#define REF_STRIDE 10 /* kimodo_bvh_ref.py --regen takes every 10th frame */

/* ---------------------------------------------------------------- formatting */

static void check_fixed(double v, const char *want) {
  char got[KX_FMT_MAX];
  size_t n = kx_fmt_fixed(v, 6, got);
  assert_int_equal(n, strlen(got));
  if (strcmp(got, want) != 0)
    fail_msg("kx_fmt_fixed(%.17g) = \"%s\", want \"%s\"", v, got, want);
}

static void test_fixed_cases(void **state) {
  (void)state;
  check_fixed(0.0, "0.000000");
  check_fixed(-0.0, "-0.000000"); /* sign kept, as printf and Python print it */
  check_fixed(-0.0000004, "-0.000000");
  check_fixed(0.0000005, "0.000000"); /* the double is just below 5e-7 */
  check_fixed(0.00000051, "0.000001");
  check_fixed(123.4567894, "123.456789");
  check_fixed(123.4567896, "123.456790");
  check_fixed(-1e-7, "-0.000000");
  check_fixed(0.0078125, "0.007812"); /* exact tie: to even */
  check_fixed(0.0234375, "0.023438"); /* exact tie: to even */
  check_fixed(-0.0234375, "-0.023438");
  check_fixed(0.9999995, "1.000000");  /* the double is just above the tie */
  check_fixed(0.99999951, "1.000000"); /* carry into the integer part */
  check_fixed(100.0, "100.000000");
  check_fixed(-98.278022, "-98.278022");
  check_fixed(1e12, "1000000000000.000000");
  check_fixed(-123456789012.5, "-123456789012.500000");
  check_fixed(9007199254740993.0, "9007199254740992.000000"); /* past 2^53 */
}

static void test_fixed_large_and_tiny(void **state) {
  (void)state;
  const double vals[] = {1e300,
                         -1e300,
                         1.7976931348623157e308,
                         5e-324,
                         -5e-324,
                         1e19,
                         9e12,
                         4.9406564584124654e-300,
                         2.2250738585072014e-308};
  for (size_t i = 0; i < sizeof vals / sizeof vals[0]; i++) {
    char got[KX_FMT_MAX], want[KX_FMT_MAX];
    kx_fmt_fixed(vals[i], 6, got);
    snprintf(want, sizeof want, "%.6f", vals[i]);
    assert_string_equal(got, want);
  }
}

static uint64_t rng_next(uint64_t *s) { /* splitmix64 */
  uint64_t z = (*s += 0x9e3779b97f4a7c15ull);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

/* Byte-identical to glibc's exact "%.Nf" over many magnitudes, exact ties included. */
static void test_fixed_matches_printf(void **state) {
  (void)state;
  uint64_t seed = 12345;
  for (int i = 0; i < 400000; i++) {
    uint64_t r = rng_next(&seed);
    double v;
    switch (i % 4) {
    case 0: /* uniform in ±1000 */
      v = ((double)(r >> 11) / 9007199254740992.0 - 0.5) * 2000.0;
      break;
    case 1: /* random exponent 1e-12 .. 1e15 */
      v = ldexp((double)(r >> 11) / 9007199254740992.0 + 0.5, (int)(r % 90) - 40);
      if (r & 1)
        v = -v;
      break;
    case 2: /* dyadic values: exact ties at 6 decimals are common */
      v = ldexp((double)(int64_t)(r % 4000000) - 2000000.0, -(int)(r % 20));
      break;
    default: /* near multiples of 5e-7 */
      v = ((double)(int64_t)(r % 2000000) - 1000000.0) * 5e-7;
      break;
    }
    int dec = (i % 7 == 0) ? (int)(r % 10) : 6;
    char got[KX_FMT_MAX], want[KX_FMT_MAX];
    kx_fmt_fixed(v, dec, got);
    snprintf(want, sizeof want, "%.*f", dec, v);
    if (strcmp(got, want) != 0)
      fail_msg("%.17g with %d decimals: \"%s\", printf \"%s\"", v, dec, got, want);
  }
}

/* The fast path's edges: a·10^d near 2^52 (where it hands over to the exact core), exact
 * ties n + 1/2 and their neighbours one ulp away at every magnitude, every decimals. */
static void test_fixed_fast_path_edges(void **state) {
  (void)state;
  uint64_t seed = 777;
  for (int i = 0; i < 200000; i++) {
    uint64_t r = rng_next(&seed);
    int dec = (int)(r % 10);
    double scale = 1.0;
    for (int k = 0; k < dec; k++) scale *= 10.0;
    /* n + 1/2 over 10^dec with n up to 2^53, then nudged by -2..2 ulps */
    double top = ldexp(1.0, 1 + (int)((r >> 8) % 53));
    double n = floor((double)(r >> 11) / 9007199254740992.0 * top);
    double v = (n + 0.5) / scale;
    int nudge = (int)((r >> 4) % 5) - 2;
    for (; nudge > 0; nudge--) v = nextafter(v, INFINITY);
    for (; nudge < 0; nudge++) v = nextafter(v, 0.0);
    if (r & 1)
      v = -v;
    char got[KX_FMT_MAX], want[KX_FMT_MAX];
    kx_fmt_fixed(v, dec, got);
    snprintf(want, sizeof want, "%.*f", dec, v);
    if (strcmp(got, want) != 0)
      fail_msg("%.17g with %d decimals: \"%s\", printf \"%s\"", v, dec, got, want);
  }
  /* around 2^52 / 10^6 exactly */
  double b = ldexp(1.0, 52) / 1e6;
  double v = b;
  for (int k = 0; k < 64; k++) v = nextafter(v, 0.0);
  for (int k = 0; k < 128; k++, v = nextafter(v, INFINITY)) {
    char got[KX_FMT_MAX], want[KX_FMT_MAX];
    kx_fmt_fixed(v, 6, got);
    snprintf(want, sizeof want, "%.6f", v);
    assert_string_equal(got, want);
  }
}

static void check_repr(double v, const char *want) {
  char got[KX_FMT_MAX];
  size_t n = kx_fmt_repr(v, got);
  assert_int_equal(n, strlen(got));
  if (strcmp(got, want) != 0)
    fail_msg("kx_fmt_repr(%.17g) = \"%s\", want \"%s\"", v, got, want);
}

/* The wanted strings are Python's repr of the same doubles. */
static void test_repr(void **state) {
  (void)state;
  check_repr(1.0 / 30.0, "0.03333333333333333");
  check_repr(1.0 / 24.0, "0.041666666666666664");
  check_repr(1.0 / 60.0, "0.016666666666666666");
  check_repr(1.0 / 120.0, "0.008333333333333333");
  check_repr(1.0 / 29.97, "0.033366700033366704");
  check_repr(1.0 / 25.0, "0.04");
  check_repr(0.5, "0.5");
  check_repr(1.0, "1.0");
  check_repr(30.0, "30.0");
  check_repr(-2.5, "-2.5");
  check_repr(0.0001, "0.0001");
  check_repr(1e-5, "1e-05");
  check_repr(1.0 / 3e5, "3.3333333333333333e-06");
  check_repr(1e15, "1000000000000000.0");
  check_repr(1e16, "1e+16");
  check_repr(1.5e16, "1.5e+16");
  check_repr(0.1, "0.1");
  check_repr(0.0, "0.0");
  check_repr(-0.0, "-0.0");
}

/* ---------------------------------------------------------------- a BVH reader */

#define BVH_MAX_JOINTS 96

typedef struct bvh_doc {
  int n; /* joints including the Root wrapper, in file order */
  char name[BVH_MAX_JOINTS][64];
  int parent[BVH_MAX_JOINTS];
  double offset[BVH_MAX_JOINTS][3];
  int nch[BVH_MAX_JOINTS];
  char ch[BVH_MAX_JOINTS][6][12];
  int first_value[BVH_MAX_JOINTS]; /* index of the joint's first channel in a frame row */
  int frames;
  char frame_time[64];
  int per_frame;
  double *values;       /* [frames][per_frame] */
  size_t hierarchy_len; /* bytes up to and including "MOTION\n" */
} bvh_doc;

static char *next_tok(char **p) {
  char *s = *p;
  while (*s == ' ' || *s == '\t' || *s == '\n' || *s == '\r') s++;
  if (!*s)
    return NULL;
  char *e = s;
  while (*e && *e != ' ' && *e != '\t' && *e != '\n' && *e != '\r') e++;
  if (*e)
    *e++ = '\0';
  *p = e;
  return s;
}

/* Parses the text (modified in place); fails the test on a syntax error. */
static void bvh_parse(char *text, bvh_doc *d) {
  memset(d, 0, sizeof *d);
  char *mot = strstr(text, "\nMOTION\n");
  assert_non_null(mot);
  d->hierarchy_len = (size_t)(mot - text) + 8;
  char *p = text;
  int stack[BVH_MAX_JOINTS], depth = 0, cur = -1, nvals = 0;
  char *t = next_tok(&p);
  assert_string_equal(t, "HIERARCHY");
  while ((t = next_tok(&p)) && strcmp(t, "MOTION") != 0) {
    if (!strcmp(t, "ROOT") || !strcmp(t, "JOINT")) {
      assert_true(d->n < BVH_MAX_JOINTS);
      cur = d->n++;
      snprintf(d->name[cur], sizeof d->name[cur], "%s", next_tok(&p));
      d->parent[cur] = depth ? stack[depth - 1] : -1;
    } else if (!strcmp(t, "{")) {
      stack[depth++] = cur;
    } else if (!strcmp(t, "}")) {
      assert_true(depth > 0);
      depth--;
    } else if (!strcmp(t, "OFFSET")) {
      for (int k = 0; k < 3; k++) d->offset[cur][k] = strtod(next_tok(&p), NULL);
    } else if (!strcmp(t, "CHANNELS")) {
      d->nch[cur] = atoi(next_tok(&p));
      assert_in_range(d->nch[cur], 0, 6);
      d->first_value[cur] = nvals;
      nvals += d->nch[cur];
      for (int k = 0; k < d->nch[cur]; k++)
        snprintf(d->ch[cur][k], sizeof d->ch[cur][k], "%s", next_tok(&p));
    } else {
      fail_msg("unexpected token \"%s\" in the hierarchy", t);
    }
  }
  assert_non_null(t);
  assert_int_equal(depth, 0);
  assert_string_equal(next_tok(&p), "Frames:");
  d->frames = atoi(next_tok(&p));
  assert_string_equal(next_tok(&p), "Frame");
  assert_string_equal(next_tok(&p), "Time:");
  snprintf(d->frame_time, sizeof d->frame_time, "%s", next_tok(&p));
  d->per_frame = nvals;
  d->values = malloc(sizeof(double) * (size_t)nvals * (size_t)(d->frames > 0 ? d->frames : 1));
  assert_non_null(d->values);
  for (int i = 0; i < nvals * d->frames; i++) {
    t = next_tok(&p);
    if (!t)
      fail_msg("motion data ends after %d of %d values", i, nvals * d->frames);
    char *end;
    d->values[i] = strtod(t, &end);
    assert_true(*end == '\0' && isfinite(d->values[i]));
  }
  assert_null(next_tok(&p)); /* nothing after the last frame */
}

static int bvh_find(const bvh_doc *d, const char *name) {
  for (int i = 0; i < d->n; i++)
    if (!strcmp(d->name[i], name))
      return i;
  return -1;
}

/* Local rotation of joint i at frame t from its Z/Y/X channels (in file order). */
static void bvh_local_rot(const bvh_doc *d, int i, int t, double r[9]) {
  const double *v = d->values + (size_t)t * d->per_frame + d->first_value[i];
  double zyx[3] = {0, 0, 0};
  int nrot = 0;
  for (int k = 0; k < d->nch[i]; k++) {
    if (!strcmp(d->ch[i][k], "Zrotation"))
      zyx[0] = v[k], nrot++;
    if (!strcmp(d->ch[i][k], "Yrotation"))
      zyx[1] = v[k], nrot++;
    if (!strcmp(d->ch[i][k], "Xrotation"))
      zyx[2] = v[k], nrot++;
  }
  assert_int_equal(nrot, 3);
  kx_euler_zyx_deg_to_mat3(zyx, r);
}

/* World positions (cm) of every joint at frame t: a joint with position channels is placed
 * there in its parent's frame (replacing its OFFSET), the others at their OFFSET. */
static void bvh_fk(const bvh_doc *d, int t, double (*pos)[3], double (*rot)[9]) {
  for (int i = 0; i < d->n; i++) {
    const double *v = d->values + (size_t)t * d->per_frame + d->first_value[i];
    double off[3] = {d->offset[i][0], d->offset[i][1], d->offset[i][2]}, local[9];
    for (int k = 0; k < d->nch[i]; k++) {
      if (!strcmp(d->ch[i][k], "Xposition"))
        off[0] = v[k];
      if (!strcmp(d->ch[i][k], "Yposition"))
        off[1] = v[k];
      if (!strcmp(d->ch[i][k], "Zposition"))
        off[2] = v[k];
    }
    bvh_local_rot(d, i, t, local);
    int p = d->parent[i];
    if (p < 0) {
      memcpy(pos[i], off, sizeof off);
      memcpy(rot[i], local, sizeof local);
    } else {
      double w[3];
      kx_mat3_vec(rot[p], off, w);
      for (int k = 0; k < 3; k++) pos[i][k] = pos[p][k] + w[k];
      kx_mat3_mul(rot[p], local, rot[i]);
    }
  }
}

/* ---------------------------------------------------------------- motions */

/* A motion from an example's motion.npz (30 joints), every `stride`-th frame, through the
 * same request path the daemon takes. */
static void motion_from_example(const char *name, int stride, kx_motion *m) {
  char path[1024];
  snprintf(path, sizeof path, "%s/examples/%s/motion.npz", kx_test_data_dir(), name);
  kx_npz z;
  kx_error err = {0};
  if (kx_npz_read_file(path, &z, &err) < 0)
    fail_msg("%s: %s", path, err.message);
  const kx_npz_array *pj = kx_npz_get(&z, "posed_joints");
  const kx_npz_array *gr = kx_npz_get(&z, "global_rot_mats");
  assert_non_null(pj);
  assert_non_null(gr);
  assert_string_equal(gr->descr, "<f4");
  int T0 = (int)gr->shape[0], J = (int)gr->shape[1];
  int T = (T0 + stride - 1) / stride;
  size_t pj_row = (size_t)J * 3 * 4, gr_row = (size_t)J * 9 * 4;
  size_t pj_n = pj_row * (size_t)T, gr_n = gr_row * (size_t)T;
  uint8_t *payload = malloc(pj_n + gr_n);
  assert_non_null(payload);
  for (int t = 0; t < T; t++) {
    memcpy(payload + (size_t)t * pj_row, (uint8_t *)pj->data + (size_t)t * stride * pj_row, pj_row);
    memcpy(payload + pj_n + (size_t)t * gr_row, (uint8_t *)gr->data + (size_t)t * stride * gr_row,
           gr_row);
  }
  char json[1024];
  int n = snprintf(json, sizeof json,
                   "{\"op\":\"export\",\"skeleton\":\"somaskel%d\",\"fps\":30,\"output\":\"t\","
                   "\"formats\":[\"bvh\"],\"arrays\":{"
                   "\"posed_joints\":{\"dtype\":\"<f4\",\"shape\":[%d,%d,3],\"offset\":0},"
                   "\"global_rot_mats\":{\"dtype\":\"<f4\",\"shape\":[%d,%d,3,3],\"offset\":%zu}}}",
                   J, T, J, T, J, pj_n);
  kx_request *req = calloc(1, sizeof *req);
  assert_non_null(req);
  if (kx_request_parse(json, (size_t)n, pj_n + gr_n, req, &err) < 0)
    fail_msg("request: %s", err.message);
  if (kx_request_motion(req, payload, 0, m, &err) < 0)
    fail_msg("motion: %s", err.message);
  free(req);
  free(payload);
  kx_npz_free(&z);
}

static char *export_text_opts(const kx_motion *m, const kx_option_set *o, size_t *len) {
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  kx_error err = {0};
  if (kx_export_bvh(m, o, &ms.base, &err) < 0)
    fail_msg("kx_export_bvh: %s: %s", kx_code_name(err.code), err.message);
  assert_int_equal(ms.base.bytes, ms.len);
  char *s = malloc(ms.len + 1);
  assert_non_null(s);
  memcpy(s, ms.data, ms.len);
  s[ms.len] = '\0';
  if (len)
    *len = ms.len;
  kx_mem_sink_release(&ms);
  return s;
}

static char *export_text(const kx_motion *m, size_t *len) { return export_text_opts(m, NULL, len); }

/* The text with bvh_euler `euler` ("wrapped", the default, is Kimodo's). */
static char *export_text_euler(const kx_motion *m, const char *euler) {
  kx_option_set o;
  kx_options_init(&o);
  kx_options_set_choice(&o, "bvh_euler", euler, NULL);
  return export_text_opts(m, &o, NULL);
}

/* ---------------------------------------------------------------- against the reference */

/* Hierarchy lines equal token by token (indentation exact), numbers within tol. */
static void compare_hierarchy_text(const char *ours, const char *ref, size_t n_ours, size_t n_ref,
                                   double tol) {
  const char *a = ours, *b = ref, *ae = ours + n_ours, *be = ref + n_ref;
  int line = 1;
  while (a < ae && b < be) {
    const char *al = memchr(a, '\n', (size_t)(ae - a)), *bl = memchr(b, '\n', (size_t)(be - b));
    assert_non_null(al);
    assert_non_null(bl);
    char la[512], lb[512];
    snprintf(la, sizeof la, "%.*s", (int)(al - a), a);
    snprintf(lb, sizeof lb, "%.*s", (int)(bl - b), b);
    size_t ia = strspn(la, " "), ib = strspn(lb, " ");
    if (ia != ib)
      fail_msg("hierarchy line %d: indentation %zu, reference %zu", line, ia, ib);
    char *pa = la, *pb = lb, *ta, *tb;
    while (1) {
      ta = next_tok(&pa);
      tb = next_tok(&pb);
      if (!ta || !tb)
        break;
      char *ea, *eb;
      double va = strtod(ta, &ea), vb = strtod(tb, &eb);
      if (*ea == '\0' && *eb == '\0' && ea != ta && eb != tb) {
        if (fabs(va - vb) > tol)
          fail_msg("hierarchy line %d: %s vs reference %s", line, ta, tb);
      } else if (strcmp(ta, tb) != 0) {
        fail_msg("hierarchy line %d: \"%s\" vs reference \"%s\"", line, ta, tb);
      }
    }
    if (ta || tb)
      fail_msg("hierarchy line %d: token counts differ", line);
    a = al + 1;
    b = bl + 1;
    line++;
  }
  assert_true(a == ae && b == be);
}

static void test_examples_match_reference(void **state) {
  (void)state;
  const kx_skeleton *s77 = kx_skeleton_get(KX_SKEL_SOMA77);
  for (size_t e = 0; e < N_EXAMPLES; e++) {
    kx_motion m;
    motion_from_example(soma_examples[e], REF_STRIDE, &m);
    assert_ptr_equal(m.skel, s77);
    char *ours = export_text(&m, NULL);
    char path[1024];
    snprintf(path, sizeof path, "%s/reference/bvh/%s.bvh", kx_test_data_dir(), soma_examples[e]);
    size_t ref_len;
    char *ref = kx_test_slurp(path, &ref_len);
    assert_non_null(ref);

    bvh_doc a, b;
    char *ours_copy = strdup(ours), *ref_copy = strdup(ref);
    bvh_parse(ours_copy, &a);
    bvh_parse(ref_copy, &b);
    compare_hierarchy_text(ours, ref, a.hierarchy_len, b.hierarchy_len, 1e-4);

    /* 77 joints plus the wrapper, named as the skeleton, children in index order */
    assert_int_equal(a.n, 78);
    assert_string_equal(a.name[0], "Root");
    assert_string_equal(a.name[1], "Hips");
    for (int j = 0; j < 77; j++) {
      int i = bvh_find(&a, s77->joint_names[j]);
      assert_true(i >= 1);
      int p = s77->parents[j];
      assert_int_equal(a.parent[i], p < 0 ? 0 : bvh_find(&a, s77->joint_names[p]));
      assert_int_equal(a.nch[i], p < 0 ? 6 : 3);
    }
    assert_int_equal(a.frames, b.frames);
    assert_int_equal(a.frames, m.T);
    assert_string_equal(a.frame_time, b.frame_time);
    assert_string_equal(a.frame_time, "0.03333333333333333");
    assert_int_equal(a.per_frame, 6 + 6 + 76 * 3);

    double worst_deg = 0, worst_cm = 0;
    for (int t = 0; t < a.frames; t++) {
      const double *va = a.values + (size_t)t * a.per_frame,
                   *vb = b.values + (size_t)t * b.per_frame;
      for (int k = 0; k < 6; k++) assert_true(va[k] == 0.0);
      for (int k = 6; k < 9; k++) {
        double d = fabs(va[k] - vb[k]);
        worst_cm = d > worst_cm ? d : worst_cm;
        if (d > 1e-3)
          fail_msg("%s frame %d: Hips position channel %d %.6f, reference %.6f", soma_examples[e],
                   t, k - 6, va[k], vb[k]);
      }
      for (int i = 1; i < a.n; i++) {
        double ra[9], rb[9];
        bvh_local_rot(&a, i, t, ra);
        bvh_local_rot(&b, i, t, rb);
        double deg = kx_mat3_angle_between(ra, rb) * 180.0 / M_PI;
        worst_deg = deg > worst_deg ? deg : worst_deg;
        if (deg > 0.01)
          fail_msg("%s frame %d joint %s: rotation differs from the reference by %.5f deg",
                   soma_examples[e], t, a.name[i], deg);
      }
    }
    print_message("%s: %d frames, worst rotation %.2e deg, Hips %.2e cm\n", soma_examples[e],
                  a.frames, worst_deg, worst_cm);
    free(a.values);
    free(b.values);
    free(ours_copy);
    free(ref_copy);
    free(ours);
    free(ref);
    kx_motion_free(&m);
  }
}

/* ---------------------------------------------------------------- our FK vs posed_joints */

static double now_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void test_examples_fk(void **state) {
  (void)state;
  const kx_skeleton *s77 = kx_skeleton_get(KX_SKEL_SOMA77);
  for (size_t e = 0; e < N_EXAMPLES; e++) {
    kx_motion m;
    motion_from_example(soma_examples[e], 1, &m);
    assert_int_equal(m.J, 77);
    double t0 = now_s();
    size_t len;
    char *text = export_text(&m, &len);
    double dt = now_s() - t0;
    bvh_doc d;
    bvh_parse(text, &d);
    assert_int_equal(d.frames, m.T);
    int map[77];
    for (int j = 0; j < 77; j++) assert_true((map[j] = bvh_find(&d, s77->joint_names[j])) >= 1);
    double(*pos)[3] = malloc(sizeof(double[3]) * (size_t)d.n);
    double(*rot)[9] = malloc(sizeof(double[9]) * (size_t)d.n);
    double worst = 0;
    for (int t = 0; t < d.frames; t++) {
      bvh_fk(&d, t, pos, rot);
      for (int j = 0; j < 77; j++)
        for (int k = 0; k < 3; k++) {
          double want_mm = m.posed_joints[((size_t)t * 77 + j) * 3 + k] * 1000.0;
          double err_mm = fabs(pos[map[j]][k] * 10.0 - want_mm);
          worst = err_mm > worst ? err_mm : worst;
          if (err_mm > 0.5)
            fail_msg("%s frame %d joint %s axis %d: BVH FK %.4f mm, posed_joints %.4f mm",
                     soma_examples[e], t, s77->joint_names[j], k, pos[map[j]][k] * 10.0, want_mm);
        }
    }
    print_message("%s: %d frames, BVH FK worst %.4f mm; export %.2f ms, %zu bytes\n",
                  soma_examples[e], m.T, worst, dt * 1e3, len);
    free(pos);
    free(rot);
    free(d.values);
    free(text);
    kx_motion_free(&m);
  }
}

/* ---------------------------------------------------------------- synthetic motions */

/* A somaskel77 motion (local rotations given) whose BVH-space local rotations L'[t][j] are
 * `want` (row-major 3x3, double): L = S[p] L' S[j]ᵀ (Hips: G = L' S[0]ᵀ); with bvh_space 0
 * the locals are `want` themselves. */
static void motion_from_locals(int T, const double *want, double fps, int bvh_space, kx_motion *m) {
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SOMA77);
  int J = 77;
  size_t rot_n = (size_t)T * J * 9 * 4, root_n = (size_t)T * 3 * 4;
  uint8_t *payload = calloc(1, rot_n + root_n);
  assert_non_null(payload);
  float *loc = (float *)payload, *root = (float *)(payload + rot_n);
  for (int t = 0; t < T; t++) {
    root[t * 3 + 0] = 0.01f * (float)t;
    root[t * 3 + 1] = 0.9f;
    root[t * 3 + 2] = -0.02f * (float)t;
    for (int j = 0; j < J; j++) {
      const double *lp = want + ((size_t)t * J + j) * 9;
      double sj[9], sp[9], tmp[9], l[9];
      kx_mat3_from_f32(s->t_pose_global_offsets[j], sj);
      kx_mat3_mul_nt(lp, sj, tmp); /* L' S[j]ᵀ */
      if (!bvh_space) {
        memcpy(l, lp, sizeof l);
      } else if (s->parents[j] < 0) {
        memcpy(l, tmp, sizeof l);
      } else {
        kx_mat3_from_f32(s->t_pose_global_offsets[s->parents[j]], sp);
        kx_mat3_mul(sp, tmp, l);
      }
      kx_mat3_to_f32(l, loc + ((size_t)t * J + j) * 9);
    }
  }
  char json[1024];
  int n = snprintf(json, sizeof json,
                   "{\"op\":\"export\",\"skeleton\":\"somaskel77\",\"fps\":%.17g,\"output\":\"g\","
                   "\"formats\":[\"bvh\"],\"arrays\":{"
                   "\"local_rot_mats\":{\"dtype\":\"<f4\",\"shape\":[%d,77,3,3],\"offset\":0},"
                   "\"root_positions\":{\"dtype\":\"<f4\",\"shape\":[%d,3],\"offset\":%zu}}}",
                   fps, T, T, rot_n);
  kx_request *req = calloc(1, sizeof *req);
  kx_error err = {0};
  assert_non_null(req);
  if (kx_request_parse(json, (size_t)n, rot_n + root_n, req, &err) < 0)
    fail_msg("request: %s", err.message);
  if (kx_request_motion(req, payload, 0, m, &err) < 0)
    fail_msg("motion: %s", err.message);
  free(req);
  free(payload);
}

static void motion_from_bvh_locals(int T, const double *want, double fps, kx_motion *m) {
  motion_from_locals(T, want, fps, 1, m);
}

/* Every joint passes through Y = ±90° (and just beside it) with arbitrary Z and X: the
 * printed angles must rebuild the intended rotation. With bvh_euler unwrapped (double
 * precision, a gimbal-lock rule) everywhere within 0.01°. Kimodo's float32 rule (wrapped)
 * has no gimbal-lock case: X = atan2(R21, R22) and Z = atan2(R10, R00) divide float32
 * rounding (~1e-6 after the chain) by cos y, so at 89.99 the rebuilt rotation is already
 * ~1.4° off and at 90 Z and X are noise (Kimodo's own text); every angle is still finite and
 * within ±180, and away from the lock (45, 0 here) within 0.025°: this motion comes as a
 * request, so its locals are generate.py's, taken from float32 globals (Kimodo's two paths
 * differ by up to 0.007° on the examples; 0.011° here, on a thumb's end). */
static void test_gimbal_lock_round_trip(void **state) {
  (void)state;
  static const double ys[] = {90.0,         -90.0, 89.9999, -89.9999, 90.0 - 1e-9,
                              -90.0 + 1e-9, 89.99, -89.99,  45.0,     0.0};
  const int ny = (int)(sizeof ys / sizeof ys[0]);
  int T = 3 * ny, J = 77;
  double *want = malloc(sizeof(double) * 9 * (size_t)T * J);
  assert_non_null(want);
  for (int t = 0; t < T; t++)
    for (int j = 0; j < J; j++) {
      double zyx[3] = {fmod(37.0 * j + 11.0 * t, 350.0) - 175.0, ys[(t + j) % ny],
                       fmod(53.0 * j + 7.0 * t, 340.0) - 170.0};
      kx_euler_zyx_deg_to_mat3(zyx, want + ((size_t)t * J + j) * 9);
    }
  kx_motion m;
  motion_from_bvh_locals(T, want, 30.0, &m);
  const kx_skeleton *s = m.skel;
  for (int kimodo = 0; kimodo < 2; kimodo++) {
    char *text = export_text_euler(&m, kimodo ? "wrapped" : "unwrapped");
    bvh_doc d;
    bvh_parse(text, &d);
    assert_int_equal(d.frames, T);
    double worst = 0;
    for (int t = 0; t < T; t++)
      for (int j = 0; j < J; j++) {
        const double y = ys[(t + j) % ny];
        const int i = bvh_find(&d, s->joint_names[j]);
        double r[9];
        bvh_local_rot(&d, i, t, r);
        double deg = kx_mat3_angle_between(r, want + ((size_t)t * J + j) * 9) * 180.0 / M_PI;
        const double *v = d.values + (size_t)t * d.per_frame + d.first_value[i] + (j ? 0 : 3);
        for (int c = 0; c < 3; c++)
          if (kimodo && !(fabs(v[c]) <= 180.0))
            fail_msg("Kimodo's frame %d joint %s: angle %g", t, s->joint_names[j], v[c]);
        if (kimodo && fabs(y) > 60.0)
          continue;
        worst = deg > worst ? deg : worst;
        if (deg > (kimodo ? 0.025 : 0.01))
          fail_msg("%s frame %d joint %s (y %.9g): rebuilt rotation off by %.5f deg",
                   kimodo ? "Kimodo's" : "unwrapped", t, s->joint_names[j], y, deg);
      }
    print_message("gimbal lock (%s): worst rebuilt rotation error %.2e deg\n",
                  kimodo ? "Kimodo's float32, |y| <= 45" : "unwrapped", worst);
    free(d.values);
    free(text);
  }
  /* the extraction itself, in double at exactly ±90 */
  for (int k = 0; k < 2; k++) {
    double zyx[3] = {33.0, k ? -90.0 : 90.0, -71.0}, r[9], back[3], r2[9];
    kx_euler_zyx_deg_to_mat3(zyx, r);
    kx_mat3_to_euler_zyx_deg(r, back);
    kx_euler_zyx_deg_to_mat3(back, r2);
    assert_true(kx_mat3_angle_between(r, r2) < 1e-9);
    assert_true(fabs(back[1] - zyx[1]) < 1e-6);
  }
  free(want);
  kx_motion_free(&m);
}

/* Hips spinning about Z by 25° a frame: with bvh_euler unwrapped the Z channel keeps
 * growing past 180° instead of jumping back by 360°; Kimodo's (wrapped) jumps back. */
static void test_channels_unwrapped(void **state) {
  (void)state;
  int T = 40, J = 77;
  double *want = calloc((size_t)T * J * 9, sizeof(double));
  assert_non_null(want);
  for (int t = 0; t < T; t++)
    for (int j = 0; j < J; j++) {
      double zyx[3] = {j == 0 ? 25.0 * t : 0.0, 0.0, 0.0};
      kx_euler_zyx_deg_to_mat3(zyx, want + ((size_t)t * J + j) * 9);
    }
  kx_motion m;
  motion_from_bvh_locals(T, want, 24.0, &m);
  for (int kimodo = 0; kimodo < 2; kimodo++) {
    char *text = export_text_euler(&m, kimodo ? "wrapped" : "unwrapped");
    bvh_doc d;
    bvh_parse(text, &d);
    assert_string_equal(d.frame_time, "0.041666666666666664");
    int hips = bvh_find(&d, "Hips");
    for (int t = 0; t < T; t++) {
      double z = d.values[(size_t)t * d.per_frame + d.first_value[hips] + 3];
      double wz = kimodo ? remainder(25.0 * t, 360.0) : 25.0 * t;
      if (fabs(z - wz) > 1e-3)
        fail_msg("%s frame %d: Hips Zrotation %.6f, want %.1f", kimodo ? "Kimodo's" : "unwrapped",
                 t, z, wz);
    }
    free(d.values);
    free(text);
  }
  free(want);
  kx_motion_free(&m);
}


/* bvh_rest standard_tpose: OFFSETs from the neutral joints (cm), channels the local
 * rotations as they are; with bvh_euler continuous a Y sweep through 90° keeps Z and X at 0
 * (the wrapped angles flip them by 180°), and every frame rebuilds the same rotation. */
static void test_tpose_continuous(void **state) {
  (void)state;
  int T = 45, J = 77;
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_SOMA77);
  const int spine = kx_skeleton_joint(s, "Spine1");
  double *want = calloc((size_t)T * J * 9, sizeof(double));
  assert_non_null(want);
  for (int t = 0; t < T; t++)
    for (int j = 0; j < J; j++) {
      double zyx[3] = {0.0, j == spine ? 4.0 * t : 0.0, 0.0};
      kx_euler_zyx_deg_to_mat3(zyx, want + ((size_t)t * J + j) * 9);
    }
  kx_motion m;
  motion_from_locals(T, want, 30.0, 0, &m);
  kx_option_set o;
  kx_options_init(&o);
  kx_options_set_choice(&o, "bvh_rest", "standard_tpose", NULL);
  for (int cont = 0; cont < 2; cont++) {
    if (cont)
      kx_options_set_choice(&o, "bvh_euler", "continuous", NULL);
    char *text = export_text_opts(&m, &o, NULL);
    bvh_doc d;
    bvh_parse(text, &d);
    for (int j = 1; j < J; j++) {
      int i = bvh_find(&d, s->joint_names[j]);
      for (int k = 0; k < 3; k++) {
        double off = (s->neutral_joints[j][k] - s->neutral_joints[s->parents[j]][k]) * 100.0;
        /* Kimodo's (cont 0) are float32 centimetres: within 2e-6 at these lengths */
        if (fabs(d.offset[i][k] - off) > (cont ? 1e-6 : 3e-6))
          fail_msg("%s OFFSET[%d] %.6f, want %.6f", s->joint_names[j], k, d.offset[i][k], off);
      }
    }
    const int i = bvh_find(&d, "Spine1");
    double zmax = 0;
    for (int t = 0; t < T; t++) {
      const double *v = d.values + (size_t)t * d.per_frame + d.first_value[i];
      double r[9];
      bvh_local_rot(&d, i, t, r);
      double deg = kx_mat3_angle_between(r, want + ((size_t)t * J + spine) * 9) * 180 / M_PI;
      if (deg > 0.01)
        fail_msg("%s frame %d: %g %g %g is %.4f deg off", cont ? "continuous" : "wrapped", t, v[0],
                 v[1], v[2], deg);
      zmax = fmax(zmax, fabs(v[0]));
      if (cont && (fabs(v[0]) > 1e-4 || fabs(v[1] - 4.0 * t) > 1e-4 || fabs(v[2]) > 1e-4))
        fail_msg("continuous frame %d: %g %g %g, want 0 %g 0", t, v[0], v[1], v[2], 4.0 * t);
    }
    if (!cont)
      assert_true(zmax > 179.0); /* Kimodo's angles do flip here */
    free(d.values);
    free(text);
  }
  free(want);
  kx_motion_free(&m);
}

/* ---------------------------------------------------------------- errors */

/* Kept angles (bvh_rotations): written where they rebuild the rotation, and the channel
 * state follows them. Hips spins about Z by 25° a frame; frames 10-19 keep the same
 * rotation two turns up (+720), the others keep angles 30° off (so they are decomposed).
 * Joint Spine1 sits at Y = 90 with a Z/X split of its own, which only the kept triple
 * gives back. unwrapped and continuous: the frames after 19 continue from +720; Kimodo's
 * (wrapped): each frame's own atan2 angle, kept ones written as kept. */
static void test_kept_angles(void **state) {
  (void)state;
  const int T = 30, J = 77, spine = kx_skeleton_joint(kx_skeleton_get(KX_SKEL_SOMA77), "Spine1");
  double *want = calloc((size_t)T * J * 9, sizeof(double));
  float *kept = calloc((size_t)T * J * 3, sizeof(float));
  assert_non_null(want);
  assert_non_null(kept);
  for (int t = 0; t < T; t++)
    for (int j = 0; j < J; j++) {
      double zyx[3] = {j == 0 ? 25.0 * t : 0.0, 0.0, 0.0};
      if (j == spine)
        zyx[0] = 30.0, zyx[1] = 90.0, zyx[2] = 40.0;
      kx_euler_zyx_deg_to_mat3(zyx, want + ((size_t)t * J + j) * 9);
      float *k = kept + ((size_t)t * J + j) * 3;
      for (int c = 0; c < 3; c++) k[c] = (float)zyx[c];
      if (j == 0)
        k[0] = t >= 10 && t < 20 ? (float)(25.0 * t + 720.0) : (float)(25.0 * t + 30.0);
    }
  static const char *const modes[] = {"unwrapped", "continuous", "wrapped"};
  for (int mode = 0; mode < 3; mode++) {
    kx_motion m;
    motion_from_bvh_locals(T, want, 30.0, &m);
    m.extras = calloc(1, sizeof *m.extras);
    assert_non_null(m.extras);
    kx_extra_array *e = &m.extras[0];
    snprintf(e->name, sizeof e->name, "bvh_rotations");
    e->dtype = KX_DT_F4, e->ndim = 3;
    e->shape[0] = (uint64_t)T, e->shape[1] = (uint64_t)J, e->shape[2] = 3;
    e->nbytes = sizeof(float) * 3 * (size_t)T * J;
    e->data = malloc(e->nbytes);
    assert_non_null(e->data);
    memcpy(e->data, kept, e->nbytes);
    m.n_extras = 1;
    kx_option_set o;
    kx_options_init(&o);
    kx_options_set_choice(&o, "bvh_euler", modes[mode], NULL);
    char *text = export_text_opts(&m, &o, NULL);
    bvh_doc d;
    bvh_parse(text, &d);
    const int hips = bvh_find(&d, "Hips"), sp = bvh_find(&d, "Spine1");
    for (int t = 0; t < T; t++) {
      const double *row = d.values + (size_t)t * d.per_frame;
      const int kept_turns = t >= 10 && t < 20;
      const double z = row[d.first_value[hips] + 3],
                   wz = mode < 2 ? 25.0 * t + (t >= 10 ? 720.0 : 0.0)
                                 : (kept_turns ? 25.0 * t + 720.0 : remainder(25.0 * t, 360.0));
      if (fabs(z - wz) > 1e-4)
        fail_msg("%s frame %d: Hips Zrotation %.6f, want %.1f", modes[mode], t, z, wz);
      const double *a = row + d.first_value[sp];
      if (a[0] != 30.0 || a[1] != 90.0 || a[2] != 40.0)
        fail_msg("frame %d: Spine1 %.6f %.6f %.6f, want the kept 30 90 40", t, a[0], a[1], a[2]);
    }
    free(d.values);
    free(text);
    /* of another shape: ignored, the angles computed */
    e->shape[2] = 1, e->shape[1] = (uint64_t)J * 3;
    text = export_text_opts(&m, &o, NULL);
    bvh_parse(text, &d);
    const double *a = d.values + d.first_value[sp];
    assert_true(fabs(a[1] - 90.0) < 1e-3 && !(a[0] == 30.0 && a[2] == 40.0));
    free(d.values);
    free(text);
    kx_motion_free(&m);
  }
  free(want);
  free(kept);
}

static void test_not_soma(void **state) {
  (void)state;
  static const kx_skel_id others[] = {KX_SKEL_G1SKEL34, KX_SKEL_SMPLX22};
  for (int i = 0; i < 2; i++) {
    kx_motion m;
    memset(&m, 0, sizeof m);
    m.skel = kx_skeleton_get(others[i]);
    m.J = m.skel->num_joints;
    m.T = 1;
    m.fps = 30;
    kx_mem_sink ms;
    kx_mem_sink_init(&ms);
    kx_error err = {0};
    assert_int_equal(kx_export_bvh(&m, NULL, &ms.base, &err), -1);
    assert_int_equal(err.code, KX_E_UNSUPPORTED_FORMAT);
    assert_int_equal(ms.len, 0);
    kx_mem_sink_release(&ms);
  }
}

static void test_non_finite_guard(void **state) {
  (void)state;
  kx_motion m;
  motion_from_example(soma_examples[0], REF_STRIDE, &m);
  m.root_positions[3 * 2 + 1] = NAN; /* only reachable by bypassing validation */
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  kx_error err = {0};
  assert_int_equal(kx_export_bvh(&m, NULL, &ms.base, &err), -1);
  assert_int_equal(err.code, KX_E_INTERNAL);
  assert_non_null(strstr(err.message, "frame 2"));
  for (size_t i = 0; i + 3 <= ms.len; i++)
    assert_false(!memcmp(ms.data + i, "nan", 3) || !memcmp(ms.data + i, "inf", 3));
  kx_mem_sink_release(&ms);
  kx_motion_free(&m);
}

/* Time of one 150-frame export (soma-01, every frame), printed for the record: no
 * assertion on it (machines differ); the text is checked by the tests above. */
static void test_time_150_frames(void **state) {
  (void)state;
  kx_motion m;
  motion_from_example(soma_examples[0], 1, &m);
  assert_int_equal(m.T, 150);
  double best = 1e30, total = 0.0;
  const int runs = 20;
  size_t bytes = 0;
  for (int r = 0; r < runs; r++) {
    kx_mem_sink ms;
    kx_mem_sink_init(&ms);
    kx_error err = {0};
    struct timespec a, b;
    clock_gettime(CLOCK_MONOTONIC, &a);
    assert_int_equal(kx_export_bvh(&m, NULL, &ms.base, &err), 0);
    clock_gettime(CLOCK_MONOTONIC, &b);
    double ms_ = (double)(b.tv_sec - a.tv_sec) * 1e3 + (double)(b.tv_nsec - a.tv_nsec) / 1e6;
    best = ms_ < best ? ms_ : best;
    total += ms_;
    bytes = ms.len;
    kx_mem_sink_release(&ms);
  }
  printf("bvh: 150 frames x 77 joints, %zu bytes: best %.3f ms, mean %.3f ms over %d runs\n", bytes,
         best, total / runs, runs);
  kx_motion_free(&m);
}

typedef struct failing_sink {
  kx_sink base;
  size_t allow; /* bytes accepted before the failure */
} failing_sink;

static int failing_write(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  failing_sink *f = (failing_sink *)s;
  (void)buf;
  if (len > f->allow)
    return kx_fail(err, KX_E_IO_ERROR, "write test.bvh: disk full");
  f->allow -= len;
  s->bytes += len;
  return 0;
}

static void test_sink_error(void **state) {
  (void)state;
  kx_motion m;
  motion_from_example(soma_examples[2], 1, &m); /* larger than one output block */
  size_t allows[] = {0, 300000};
  for (int i = 0; i < 2; i++) {
    failing_sink fs = {.base = {.write = failing_write, .bytes = 0}, .allow = allows[i]};
    kx_error err = {0};
    assert_int_equal(kx_export_bvh(&m, NULL, &fs.base, &err), -1);
    assert_int_equal(err.code, KX_E_IO_ERROR);
    assert_non_null(strstr(err.message, "test.bvh"));
  }
  kx_motion_free(&m);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_fixed_cases),
      cmocka_unit_test(test_fixed_large_and_tiny),
      cmocka_unit_test(test_fixed_matches_printf),
      cmocka_unit_test(test_fixed_fast_path_edges),
      cmocka_unit_test(test_repr),
      cmocka_unit_test(test_examples_match_reference),
      cmocka_unit_test(test_examples_fk),
      cmocka_unit_test(test_gimbal_lock_round_trip),
      cmocka_unit_test(test_channels_unwrapped),
      cmocka_unit_test(test_tpose_continuous),
      cmocka_unit_test(test_kept_angles),
      cmocka_unit_test(test_not_soma),
      cmocka_unit_test(test_non_finite_guard),
      cmocka_unit_test(test_sink_error),
      cmocka_unit_test(test_time_150_frames),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
