/* FBX exporter: the container (header, every record's end offset and property bytes, null
 * records, the footer's 16-byte alignment and tail), the objects against the skeleton and a
 * synthetic motion (one LimbNode per joint, counts in Definitions, unique ids, connections
 * to existing objects), key times in ticks, the rotation curves rebuilding the local
 * rotations, reproducible bytes, fbx_mesh false, and the error paths (a sink that fails, a
 * motion that is not normalised). Deflated arrays are inflated with zlib. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

#include <cmocka.h>

#include "export/fbx_doc.h"
#include "export/formats.h"
#include "motion/motion.h"
#include "motion/rotation.h"
#include "motion/skeleton.h"

#define T_FRAMES 9

/* Joint j turns about a tilted axis by 25°·t·(j % 5) (past 180° on later frames, so the
 * Euler curves must unwrap), the root moves. */
static void make_motion(kx_skel_id id, double fps, kx_motion *m) {
  const kx_skeleton *s = kx_skeleton_get(id);
  const int J = s->num_joints;
  float *loc = malloc(sizeof(float) * T_FRAMES * J * 9),
        *root = malloc(sizeof(float) * T_FRAMES * 3);
  assert_non_null(loc);
  assert_non_null(root);
  for (int t = 0; t < T_FRAMES; t++) {
    root[t * 3 + 0] = 0.1f * t, root[t * 3 + 1] = 0.9f, root[t * 3 + 2] = -0.05f * t;
    for (int j = 0; j < J; j++) {
      double a = 25.0 * t * (j % 5) * M_PI / 180.0, aa[3] = {0.6 * a, 0.0, 0.8 * a}, r[9];
      kx_axis_angle_to_mat3(aa, r);
      kx_mat3_to_f32(r, loc + ((size_t)t * J + j) * 9);
    }
  }
  const uint64_t rs[4] = {T_FRAMES, (uint64_t)J, 3, 3}, ps[2] = {T_FRAMES, 3};
  const kx_array_view views[2] = {{"local_rot_mats", KX_DT_F4, 4, rs, loc},
                                  {"root_positions", KX_DT_F4, 2, ps, root}};
  const kx_motion_input in = {id, T_FRAMES, fps, 0, 2, views, 0, 0};
  kx_error err = {0};
  if (kx_motion_build(&in, m, &err) < 0)
    fail_msg("build: %s", err.message);
  free(loc);
  free(root);
}

static uint32_t u32(const uint8_t *p) {
  uint32_t v;
  memcpy(&v, p, 4);
  return v;
}

/* ---- a record walker ---- */

#define MAX_RECORDS 20000

typedef struct rec {
  char name[64];
  int depth, parent; /* index of the enclosing record, -1 at the top */
  const uint8_t *props;
  uint32_t nprops;
} rec;

typedef struct file {
  uint8_t *data;
  size_t len;
  rec *r;
  int n;
} file;

/* Skips one property; returns its size. */
static size_t prop_size(const uint8_t *p) {
  switch (p[0]) {
  case 'C':
    return 2;
  case 'Y':
    return 3;
  case 'I':
  case 'F':
    return 5;
  case 'L':
  case 'D':
    return 9;
  case 'S':
  case 'R':
    return 5 + u32(p + 1);
  case 'f':
  case 'd':
  case 'i':
  case 'l':
  case 'b':
    return 13 + u32(p + 9);
  }
  fail_msg("property type %c", p[0]);
  return 0;
}

static size_t walk(file *f, size_t at, int depth, int parent) {
  const uint32_t end = u32(f->data + at), np = u32(f->data + at + 4), plen = u32(f->data + at + 8);
  const uint8_t nl = f->data[at + 12];
  assert_true(end > at && end <= f->len);
  assert_true(f->n < MAX_RECORDS && nl < 64);
  rec *r = &f->r[f->n];
  const int me = f->n++;
  memcpy(r->name, f->data + at + 13, nl);
  r->name[nl] = '\0';
  r->depth = depth, r->parent = parent, r->nprops = np;
  r->props = f->data + at + 13 + nl;
  size_t p = at + 13 + nl;
  for (uint32_t i = 0; i < np; i++) p += prop_size(f->data + p);
  assert_int_equal(p - (at + 13 + nl), plen);
  int children = 0;
  while (p < end) {
    if (u32(f->data + p) == 0) { /* the null record closes the list */
      static const uint8_t zero[13] = {0};
      assert_memory_equal(f->data + p, zero, 13);
      p += 13;
      break;
    }
    p = walk(f, p, depth + 1, me);
    children++;
  }
  assert_int_equal(p, end);
  /* a null record after children, and after a record without property */
  if (children || np == 0)
    assert_memory_equal(f->data + end - 13, "\0\0\0\0\0\0\0\0\0\0\0\0", 13);
  return end;
}

static void export_fbx(const kx_motion *m, int mesh, file *f) {
  kx_option_set o;
  kx_options_init(&o);
  kx_error err = {0};
  assert_int_equal(kx_options_set_bool(&o, "fbx_mesh", mesh, &err), 0);
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  if (kx_export_fbx(m, &o, &ms.base, &err) < 0)
    fail_msg("fbx: %s", err.message);
  f->data = ms.data, f->len = ms.len;
  f->r = calloc(MAX_RECORDS, sizeof *f->r);
  f->n = 0;
  assert_memory_equal(f->data, "Kaydara FBX Binary  \0\x1a\0", 23);
  assert_int_equal(u32(f->data + 23), 7400);
  size_t p = 27;
  while (u32(f->data + p) != 0) p = walk(f, p, 0, -1);
  p += 13; /* the top level's null record */
  /* footer: 20-byte id, zeros to a 16-byte boundary (1 to 16), version, 120 zeros, tail */
  const size_t tail = f->len - 140;
  assert_true(tail > p + 20 && tail - (p + 20) <= 16 && tail % 16 == 0);
  assert_int_equal(u32(f->data + tail), 7400);
  assert_int_equal(f->data[f->len - 16], 0xf8);
}

static void free_file(file *f) {
  free(f->data);
  free(f->r);
}

static int count(const file *f, const char *name, int depth) {
  int n = 0;
  for (int i = 0; i < f->n; i++) n += f->r[i].depth == depth && strcmp(f->r[i].name, name) == 0;
  return n;
}

static int64_t prop_i64(const rec *r, int k) {
  const uint8_t *p = r->props;
  for (int i = 0; i < k; i++) p += prop_size(p);
  int64_t v = 0;
  if (p[0] == 'L')
    memcpy(&v, p + 1, 8);
  else if (p[0] == 'I') {
    int32_t i32;
    memcpy(&i32, p + 1, 4);
    v = i32;
  } else
    fail_msg("property %d of %s is %c", k, r->name, p[0]);
  return v;
}

/* The array property 0 of r, inflated when deflated, into out (n elements of size sz). */
static uint32_t array(const rec *r, void *out, size_t cap) {
  const uint8_t *p = r->props;
  const uint32_t n = u32(p + 1), enc = u32(p + 5), len = u32(p + 9);
  const size_t sz = (p[0] == 'd' || p[0] == 'l') ? 8 : 4;
  assert_true(n * sz <= cap);
  if (enc == 0) {
    assert_int_equal(len, n * sz);
    memcpy(out, p + 13, len);
  } else {
    assert_int_equal(enc, 1);
    assert_true(n * sz > 128 && len < n * sz); /* deflated only when that shortens it */
    uLongf got = (uLongf)cap;
    assert_int_equal(uncompress(out, &got, p + 13, len), Z_OK);
    assert_int_equal(got, n * sz);
  }
  return n;
}

static const rec *child(const file *f, int parent, const char *name) {
  for (int i = parent + 1; i < f->n; i++)
    if (f->r[i].parent == parent && strcmp(f->r[i].name, name) == 0)
      return &f->r[i];
  return NULL;
}

static int index_of(const file *f, const rec *r) { return (int)(r - f->r); }

static void check_objects(const file *f, const kx_motion *m, int mesh) {
  const int J = m->J;
  const int top_objects = 8; /* FBXHeaderExtension FileId CreationTime Creator GlobalSettings
                                Documents References Definitions: Objects is the 9th */
  const rec *objects = NULL;
  for (int i = 0, k = 0; i < f->n; i++)
    if (f->r[i].depth == 0 && k++ == top_objects)
      objects = &f->r[i];
  assert_non_null(objects);
  assert_string_equal(objects->name, "Objects");
  int limb = 0, total = 0;
  int64_t *ids = calloc(MAX_RECORDS, sizeof *ids);
  for (int i = 0; i < f->n; i++) {
    if (f->r[i].parent != index_of(f, objects))
      continue;
    ids[total++] = prop_i64(&f->r[i], 0);
    if (strcmp(f->r[i].name, "Model") == 0) {
      const uint8_t *p = f->r[i].props + 9;
      p += prop_size(p);
      limb += u32(p + 1) == 8 && memcmp(p + 5, "LimbNode", 8) == 0;
    }
  }
  assert_int_equal(limb, J);
  for (int i = 0; i < total; i++) {
    assert_true(ids[i] != 0);
    for (int k = 0; k < i; k++) assert_true(ids[k] != ids[i]);
  }
  /* Definitions: Count = objects + GlobalSettings */
  const rec *defs = NULL;
  for (int i = 0; i < f->n; i++)
    if (f->r[i].depth == 0 && strcmp(f->r[i].name, "Definitions") == 0)
      defs = &f->r[i];
  assert_int_equal(prop_i64(child(f, index_of(f, defs), "Count"), 0), total + 1);
  const int want_models = J + mesh;
  int models = 0;
  for (int i = 0; i < f->n; i++)
    models += f->r[i].parent == index_of(f, objects) && strcmp(f->r[i].name, "Model") == 0;
  assert_int_equal(models, want_models);
  /* every connection's two ends exist (0: the scene root) */
  for (int i = 0; i < f->n; i++) {
    if (strcmp(f->r[i].name, "C") != 0)
      continue;
    for (int k = 1; k <= 2; k++) {
      const int64_t id = prop_i64(&f->r[i], k);
      int found = id == 0 && k == 2;
      for (int q = 0; q < total && !found; q++) found = ids[q] == id;
      assert_true(found);
    }
  }
  assert_int_equal(count(f, "Geometry", 1), mesh);
  assert_int_equal(count(f, "AnimationCurve", 1), 3 * (J + 1));
  free(ids);
}

/* b (X Y Z degrees) is, of the triples of its rotation ((x, y, z), (x+180, 180-y, z+180),
 * each angle moved by whole turns), the one nearest a: no jump by 360, no flip by 180. */
static int nearest(const double a[3], const double b[3]) {
  const double cand[2][3] = {{b[0], b[1], b[2]}, {b[0] + 180.0, 180.0 - b[1], b[2] + 180.0}};
  double best = INFINITY, got = 0.0;
  for (int c = 0; c < 2; c++) {
    double d = 0.0;
    for (int k = 0; k < 3; k++) {
      const double w = cand[c][k] + 360.0 * nearbyint((a[k] - cand[c][k]) / 360.0);
      d += (w - a[k]) * (w - a[k]);
    }
    best = fmin(best, d);
  }
  for (int k = 0; k < 3; k++) got += (b[k] - a[k]) * (b[k] - a[k]);
  return sqrt(got) <= sqrt(best) + 1e-3;
}

/* Key times, and joint j's curves rebuilding its local rotation (R = Rz·Ry·Rx) each frame. */
static void check_curves(const file *f, const kx_motion *m) {
  int64_t kt[T_FRAMES];
  float v[3][T_FRAMES];
  int curve = 0;
  for (int i = 0; i < f->n; i++) {
    if (f->r[i].depth != 1 || strcmp(f->r[i].name, "AnimationCurve") != 0)
      continue;
    const int idx = i;
    assert_int_equal(array(child(f, idx, "KeyTime"), kt, sizeof kt), T_FRAMES);
    for (int t = 0; t < T_FRAMES; t++) assert_true(kt[t] == kx_fbx_ktime(t, m->fps));
    const int axis = curve % 3, j = curve / 3;
    assert_int_equal(array(child(f, idx, "KeyValueFloat"), v[axis], sizeof v[axis]), T_FRAMES);
    curve++;
    if (axis != 2 || j >= m->J)
      continue;
    for (int t = 0; t < T_FRAMES; t++) {
      const double zyx[3] = {v[2][t], v[1][t], v[0][t]};
      double R[9], L[9];
      kx_euler_zyx_deg_to_mat3(zyx, R);
      kx_mat3_from_f32(m->local_rot_mats + ((size_t)t * m->J + j) * 9, L);
      assert_true(kx_mat3_angle_between(R, L) < 1e-5);
      if (t > 0) {
        const double a[3] = {v[0][t - 1], v[1][t - 1], v[2][t - 1]},
                     b[3] = {v[0][t], v[1][t], v[2][t]};
        assert_true(nearest(a, b));
      }
    }
  }
  assert_int_equal(curve, 3 * (m->J + 1));
  /* the root's translation curves, last: root_positions in centimetres */
  for (int t = 0; t < T_FRAMES; t++)
    for (int k = 0; k < 3; k++)
      assert_true(fabsf(v[k][t] - m->root_positions[t * 3 + k] * 100.0f) < 1e-4f);
}

static void test_every_skeleton(void **state) {
  (void)state;
  const kx_skel_id ids[] = {KX_SKEL_SOMA77, KX_SKEL_G1SKEL34, KX_SKEL_SMPLX22};
  for (size_t i = 0; i < sizeof ids / sizeof ids[0]; i++)
    for (int mesh = 0; mesh <= 1; mesh++) {
      kx_motion m;
      make_motion(ids[i], 30.0, &m);
      file f, g;
      export_fbx(&m, mesh, &f);
      check_objects(&f, &m, mesh);
      check_curves(&f, &m);
      export_fbx(&m, mesh, &g); /* the same bytes again */
      assert_int_equal(f.len, g.len);
      assert_memory_equal(f.data, g.data, f.len);
      free_file(&f);
      free_file(&g);
      kx_motion_free(&m);
    }
}

static void test_ktime(void **state) {
  (void)state;
  assert_true(kx_fbx_ktime(1, 30.0) == INT64_C(1539538600));
  assert_true(kx_fbx_ktime(3, 24.0) == INT64_C(5773269750));
  assert_true(kx_fbx_ktime(2, 12.5) == INT64_C(7389785280));
  /* a rate that does not divide the tick rate: rounded */
  assert_true(kx_fbx_ktime(7, 29.97) == llround(7 * 46186158000.0 / 29.97));
  kx_motion m;
  make_motion(KX_SKEL_SMPLX22, 12.5, &m);
  file f;
  export_fbx(&m, 0, &f);
  check_curves(&f, &m);
  free_file(&f);
  kx_motion_free(&m);
}

static int failing_write(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  (void)s, (void)buf, (void)len;
  return kx_fail(err, KX_E_IO_ERROR, "disk full");
}

static void test_errors(void **state) {
  (void)state;
  kx_motion m;
  make_motion(KX_SKEL_G1SKEL34, 30.0, &m);
  kx_sink bad = {.write = failing_write};
  kx_error err = {0};
  assert_int_equal(kx_export_fbx(&m, NULL, &bad, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  kx_motion broken = m;
  broken.local_rot_mats = NULL;
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  assert_int_equal(kx_export_fbx(&broken, NULL, &ms.base, &err), -1);
  assert_int_equal(err.code, KX_E_INTERNAL);
  assert_int_equal(ms.len, 0);
  kx_mem_sink_release(&ms);
  kx_motion_free(&m);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_every_skeleton),
      cmocka_unit_test(test_ktime),
      cmocka_unit_test(test_errors),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
