/* BVH exporter (number formatting: test_numfmt.c): the text against the numpy reference
 * (tests/tools/kimodo_bvh_ref.py → tests/data/reference/bvh/), our own BVH forward
 * kinematics against the motion's posed_joints, error paths (angles: test_bvh_angles.c). */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <cmocka.h>

#include "export/formats.h"
#include "motion/motion.h"
#include "import/npz_read.h"
#include "export/numfmt.h"
#include "motion/rotation.h"
#include "motion/skeleton.h"
#include "bvhtest.h"
#include "testutil.h"

static const char *const soma_examples[] = {
    "soma-01_single_text_prompt",
    "soma-03_full_body_keyframes",
    "soma-05_root_path",
    "soma-07_mixed_constraints",
};
#define N_EXAMPLES (sizeof soma_examples / sizeof soma_examples[0])
#define REF_STRIDE 10 /* kimodo_bvh_ref.py --regen takes every 10th frame */

/* ---------------------------------------------------------------- motions */

/* A motion from an example's motion.npz (30 joints), every `stride`-th frame, through the
 * motion builder the daemon and the CLI call. */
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
  const uint64_t pj_shape[3] = {(uint64_t)T, (uint64_t)J, 3},
                 gr_shape[4] = {(uint64_t)T, (uint64_t)J, 3, 3};
  const kx_array_view views[2] = {
      {.name = "posed_joints", .dtype = KX_DT_F4, .ndim = 3, .shape = pj_shape, .data = payload},
      {.name = "global_rot_mats",
       .dtype = KX_DT_F4,
       .ndim = 4,
       .shape = gr_shape,
       .data = payload + pj_n},
  };
  assert_true(J == 30 || J == 77);
  kx_motion_input in = {.skeleton = J == 30 ? KX_SKEL_SOMA30 : KX_SKEL_SOMA77,
                        .T = T,
                        .fps = 30,
                        .n_arrays = 2,
                        .arrays = views};
  if (kx_motion_build(&in, m, &err) < 0)
    fail_msg("motion: %s", err.message);
  free(payload);
  kx_npz_free(&z);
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

/* A sink with write only (no reserve): the exporter formats into its bounce buffer. */
typedef struct copy_sink {
  kx_sink base;
  kx_mem_sink ms;
  int writes;
} copy_sink;

static int copy_write(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  copy_sink *c = (copy_sink *)s;
  c->writes++;
  s->bytes += len;
  return kx_sink_write(&c->ms.base, buf, len, err);
}

/* The same text in place in the memory sink, in place in the file sink's buffer (grown),
 * and through the bounce buffer of a sink without reserve; on a full disk the file sink's
 * io_error names the file. The clip is longer than one room (BVH_OUT_ROOM). */
static void test_sink_paths_same_text(void **state) {
  (void)state;
  kx_motion m;
  motion_from_example(soma_examples[2], 1, &m);
  kx_error err = {0};
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  assert_int_equal(kx_export_bvh(&m, NULL, &ms.base, &err), 0);
  assert_true(ms.len > (512u << 10));
  assert_int_equal(ms.base.bytes, ms.len);

  copy_sink c = {.base = {.write = copy_write}};
  kx_mem_sink_init(&c.ms);
  assert_int_equal(kx_export_bvh(&m, NULL, &c.base, &err), 0);
  assert_true(c.writes >= 3);
  assert_int_equal(c.ms.len, ms.len);
  assert_memory_equal(c.ms.data, ms.data, ms.len);
  kx_mem_sink_release(&c.ms);

  char path[] = "/tmp/kx-test-bvh-XXXXXX";
  int fd = mkstemp(path);
  assert_true(fd >= 0);
  kx_file_sink fs;
  assert_int_equal(kx_file_sink_init(&fs, fd, path, &err), 0);
  assert_int_equal(kx_export_bvh(&m, NULL, &fs.base, &err), 0);
  assert_int_equal(kx_file_sink_flush(&fs, &err), 0);
  kx_file_sink_release(&fs);
  close(fd);
  size_t len;
  uint8_t *got = kx_test_slurp(path, &len);
  assert_int_equal(len, ms.len);
  assert_memory_equal(got, ms.data, len);
  free(got);
  unlink(path);

  fd = open("/dev/full", O_WRONLY);
  if (fd >= 0) {
    assert_int_equal(kx_file_sink_init(&fs, fd, "out/root_path.bvh", &err), 0);
    kx_error_clear(&err);
    assert_int_equal(kx_export_bvh(&m, NULL, &fs.base, &err), -1); /* the second room */
    assert_int_equal(err.code, KX_E_IO_ERROR);
    assert_non_null(strstr(err.message, "out/root_path.bvh"));
    assert_non_null(strstr(err.message, "No space left on device"));
    kx_file_sink_release(&fs);
    close(fd);
  }
  kx_mem_sink_release(&ms);
  kx_motion_free(&m);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_examples_match_reference),
      cmocka_unit_test(test_examples_fk),
      cmocka_unit_test(test_not_soma),
      cmocka_unit_test(test_non_finite_guard),
      cmocka_unit_test(test_sink_error),
      cmocka_unit_test(test_sink_paths_same_text),
      cmocka_unit_test(test_time_150_frames),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
