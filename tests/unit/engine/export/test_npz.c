/* The Kimodo NPZ exporter and the npz writer: key order, dtypes, shapes and values read back
 * with our reader, and numpy (np.load without allow_pickle + zipfile.testzip) loads every
 * file we write: stored, deflated, forced zip64 and an AMASS-like set of 0-d '<U7', '<i8',
 * '<f8' arrays. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>

#include "export/formats.h"
#include "import/npz_read.h"
#include "export/npz_writer.h"
#include "testutil.h"

#define PY KX_TEST_PY

/* Value of element i of the float array with tag k; the Python checker uses the same rule. */
static float val(int k, size_t i) { return (float)((double)(k * 1000) + (double)i) * 0.5f; }

static float *floats(int k, size_t n) {
  float *p = malloc(n * sizeof *p);
  assert_non_null(p);
  for (size_t i = 0; i < n; i++) p[i] = val(k, i);
  return p;
}

static uint8_t *bools(size_t n) {
  uint8_t *p = malloc(n);
  assert_non_null(p);
  for (size_t i = 0; i < n; i++) p[i] = i % 3 == 0;
  return p;
}

/* Tags: local 0, global 1, posed 2, root 3, smooth 4, heading 6, text_embedding 7. */
/* The format options the exporters get; reset wherever a test makes its motion. */
static kx_option_set opts;

static void make_motion(kx_motion *m, int T, int J, int optional, int extras, int compress) {
  memset(m, 0, sizeof *m);
  m->T = T;
  m->J = J;
  m->fps = 30;
  size_t t = (size_t)T, j = (size_t)J;
  m->local_rot_mats = floats(0, t * j * 9);
  m->global_rot_mats = floats(1, t * j * 9);
  m->posed_joints = floats(2, t * j * 3);
  m->root_positions = floats(3, t * 3);
  if (optional) {
    m->smooth_root_pos = floats(4, t * 3);
    m->foot_contacts = bools(t * 4);
    m->global_root_heading = floats(6, t * 2);
  }
  if (extras) {
    m->n_extras = 3;
    m->extras = calloc(3, sizeof *m->extras);
    assert_non_null(m->extras);
    kx_extra_array *x = m->extras;
    strcpy(x[0].name, "text_embedding");
    x[0].dtype = KX_DT_F4;
    x[0].ndim = 2;
    x[0].shape[0] = t;
    x[0].shape[1] = 5;
    x[0].data = floats(7, t * 5);
    x[0].nbytes = t * 5 * 4;
    strcpy(x[1].name, "mask");
    x[1].dtype = KX_DT_B1;
    x[1].ndim = 1;
    x[1].shape[0] = t;
    x[1].data = bools(t);
    x[1].nbytes = t;
    strcpy(x[2].name, "labels");
    x[2].dtype = KX_DT_U1;
    x[2].ndim = 2;
    x[2].shape[0] = 2;
    x[2].shape[1] = 3;
    uint8_t *l = malloc(6);
    for (int i = 0; i < 6; i++) l[i] = (uint8_t)(i * 7);
    x[2].data = l;
    x[2].nbytes = 6;
  }
  kx_options_init(&opts);
  kx_options_set_bool(&opts, "compress", compress, NULL);
}

static void free_motion(kx_motion *m) {
  free(m->local_rot_mats);
  free(m->global_rot_mats);
  free(m->posed_joints);
  free(m->root_positions);
  free(m->smooth_root_pos);
  free(m->foot_contacts);
  free(m->global_root_heading);
  for (int i = 0; i < m->n_extras; i++) free(m->extras[i].data);
  free(m->extras);
}

typedef struct expect {
  const char *name, *descr;
  int ndim;
  uint64_t shape[4];
  int tag; /* -1 bools, -2 labels */
} expect;

static int expected_keys(int T, int J, int optional, int extras, expect *e) {
  uint64_t t = (uint64_t)T, j = (uint64_t)J;
  int n = 0;
  e[n++] = (expect){"local_rot_mats", "<f4", 4, {t, j, 3, 3}, 0};
  e[n++] = (expect){"global_rot_mats", "<f4", 4, {t, j, 3, 3}, 1};
  e[n++] = (expect){"posed_joints", "<f4", 3, {t, j, 3}, 2};
  e[n++] = (expect){"root_positions", "<f4", 2, {t, 3}, 3};
  if (optional) {
    e[n++] = (expect){"smooth_root_pos", "<f4", 2, {t, 3}, 4};
    e[n++] = (expect){"foot_contacts", "|b1", 2, {t, 4}, -1};
    e[n++] = (expect){"global_root_heading", "<f4", 2, {t, 2}, 6};
  }
  if (extras) {
    e[n++] = (expect){"text_embedding", "<f4", 2, {t, 5}, 7};
    e[n++] = (expect){"mask", "|b1", 1, {t}, -1};
    e[n++] = (expect){"labels", "|u1", 2, {2, 3}, -2};
  }
  return n;
}

static void check_readback(const kx_mem_sink *ms, int T, int J, int optional, int extras) {
  kx_npz z;
  kx_error err;
  if (kx_npz_read_mem(ms->data, ms->len, &z, &err) != 0)
    fail_msg("read back: %s", err.message);
  expect e[10];
  int n = expected_keys(T, J, optional, extras, e);
  assert_int_equal(z.n, n);
  for (int k = 0; k < n; k++) {
    const kx_npz_array *a = &z.arrays[k];
    assert_string_equal(a->name, e[k].name);
    assert_string_equal(a->descr, e[k].descr);
    assert_int_equal(a->ndim, e[k].ndim);
    size_t count = 1;
    for (int d = 0; d < a->ndim; d++) {
      assert_int_equal(a->shape[d], e[k].shape[d]);
      count *= (size_t)a->shape[d];
    }
    if (e[k].tag >= 0) {
      assert_int_equal(a->nbytes, count * 4);
      const float *f = a->data;
      for (size_t i = 0; i < count; i++) assert_true(f[i] == val(e[k].tag, i));
    } else {
      assert_int_equal(a->nbytes, count);
      const uint8_t *b = a->data;
      for (size_t i = 0; i < count; i++)
        assert_int_equal(b[i], e[k].tag == -1 ? (i % 3 == 0) : (uint8_t)(i * 7));
    }
  }
  assert_ptr_equal(kx_npz_get(&z, "posed_joints"), &z.arrays[2]);
  kx_npz_free(&z);
}

static void export_mem(kx_mem_sink *ms, const kx_motion *m) {
  kx_error err;
  kx_mem_sink_init(ms);
  if (kx_export_npz(m, &opts, &ms->base, &err) != 0)
    fail_msg("export: %s", err.message);
}

static void test_export_readback(void **state) {
  (void)state;
  for (int compress = 0; compress < 2; compress++)
    for (int optional = 0; optional < 2; optional++)
      for (int extras = 0; extras < 2; extras++) {
        kx_motion m;
        make_motion(&m, 7, 5, optional, extras, compress);
        kx_mem_sink ms;
        export_mem(&ms, &m);
        check_readback(&ms, 7, 5, optional, extras);
        /* first member stored/deflated as asked (method at local header offset 8) */
        assert_int_equal(ms.data[8], compress ? 8 : 0);
        kx_mem_sink_release(&ms);
        free_motion(&m);
      }
}

static void test_compressed_is_smaller(void **state) {
  (void)state;
  kx_motion m;
  kx_mem_sink a, b;
  make_motion(&m, 150, 77, 1, 0, 0);
  export_mem(&a, &m);
  kx_options_set_bool(&opts, "compress", 1, NULL);
  export_mem(&b, &m);
  assert_true(b.len < a.len);
  check_readback(&a, 150, 77, 1, 0);
  check_readback(&b, 150, 77, 1, 0);
  kx_mem_sink_release(&a);
  kx_mem_sink_release(&b);
  free_motion(&m);
}

static int failing_write(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  (void)buf;
  if (s->bytes + len > 5000)
    return kx_fail(err, KX_E_IO_ERROR, "write x.npz: No space left on device");
  s->bytes += len;
  return 0;
}

static void test_export_propagates_sink_error(void **state) {
  (void)state;
  kx_motion m;
  make_motion(&m, 30, 5, 1, 1, 0);
  kx_sink s = {.write = failing_write};
  kx_error err;
  assert_int_equal(kx_export_npz(&m, &opts, &s, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "x.npz"));
  free_motion(&m);
}

static void test_writer_rejects_bad_arguments(void **state) {
  (void)state;
  kx_mem_sink ms;
  kx_npz_writer w;
  kx_error err;
  kx_mem_sink_init(&ms);
  assert_int_equal(kx_npz_begin(&w, &ms.base, 0, &err), 0);
  float f[6] = {0};
  uint64_t shape[9] = {2, 3, 1, 1, 1, 1, 1, 1, 1};
  assert_int_equal(kx_npz_add(&w, "posed", "<f4", 2, shape, f, 20, &err), -1); /* 24 needed */
  assert_int_equal(err.code, KX_E_INTERNAL);
  assert_non_null(strstr(err.message, "posed"));
  assert_int_equal(kx_npz_add(&w, "a", ">f4", 2, shape, f, 24, &err), -1);
  assert_int_equal(kx_npz_add(&w, "a", "<f4", 9, shape, f, 24, &err), -1);
  assert_int_equal(kx_npz_add(&w, "", "<f4", 2, shape, f, 24, &err), -1);
  assert_int_equal(kx_npz_add(&w, "a", "<f4", 2, shape, f, 24, &err), 0);
  assert_int_equal(kx_npz_end(&w, &err), 0);
  kx_npz_release(&w);
  kx_npz z;
  assert_int_equal(kx_npz_read_mem(ms.data, ms.len, &z, &err), 0);
  assert_int_equal(z.n, 1); /* refused arrays left nothing behind */
  kx_npz_free(&z);
  kx_mem_sink_release(&ms);
}

/* ---- numpy ----------------------------------------------------------- */


static const char kimodo_check_py[] =
    "import sys, zipfile, numpy as np\n"
    "path = sys.argv[1]; T, J, optional, extras = map(int, sys.argv[2:6])\n"
    "keys = [('local_rot_mats', (T, J, 3, 3), 0), ('global_rot_mats', (T, J, 3, 3), 1),\n"
    "        ('posed_joints', (T, J, 3), 2), ('root_positions', (T, 3), 3)]\n"
    "if optional:\n"
    "    keys += [('smooth_root_pos', (T, 3), 4), ('foot_contacts', (T, 4), -1),\n"
    "             ('global_root_heading', (T, 2), 6)]\n"
    "if extras:\n"
    "    keys += [('text_embedding', (T, 5), 7), ('mask', (T,), -1), ('labels', (2, 3), -2)]\n"
    "assert zipfile.ZipFile(path).testzip() is None\n"
    "with np.load(path, allow_pickle=False) as z:\n"
    "    assert z.files == [k for k, _, _ in keys], z.files\n"
    "    for k, shape, tag in keys:\n"
    "        a = z[k]\n"
    "        n = int(np.prod(shape))\n"
    "        assert a.shape == shape, (k, a.shape)\n"
    "        if tag == -1:\n"
    "            assert a.dtype == np.bool_, (k, a.dtype)\n"
    "            want = (np.arange(n) % 3 == 0).reshape(shape)\n"
    "        elif tag == -2:\n"
    "            assert a.dtype == np.uint8, (k, a.dtype)\n"
    "            want = (np.arange(n) * 7).astype(np.uint8).reshape(shape)\n"
    "        else:\n"
    "            assert a.dtype == np.dtype('<f4'), (k, a.dtype)\n"
    "            want = ((tag * 1000 + np.arange(n, dtype=np.float64)).astype(np.float32)\n"
    "                    * np.float32(0.5)).reshape(shape)\n"
    "        assert np.array_equal(a, want), k\n"
    "print('numpy ok', path)\n";

static const char amass_check_py[] =
    "import sys, zipfile, numpy as np\n"
    "path = sys.argv[1]; T = int(sys.argv[2])\n"
    "assert zipfile.ZipFile(path).testzip() is None\n"
    "with np.load(path, allow_pickle=False) as z:\n"
    "    assert z.files == ['trans', 'gender', 'surface_model_type', 'num_betas',\n"
    "                       'mocap_frame_rate', 'betas', 'pose_jaw', 'empty'], z.files\n"
    "    g = z['gender']\n"
    "    assert g.dtype == np.dtype('<U7') and g.shape == () and str(g) == 'neutral', g\n"
    "    s = z['surface_model_type']\n"
    "    assert s.dtype == np.dtype('<U5') and s.shape == () and str(s) == 'smplx', s\n"
    "    n = z['num_betas']\n"
    "    assert n.dtype == np.dtype('<i8') and n.shape == () and int(n) == 16, n\n"
    "    r = z['mocap_frame_rate']\n"
    "    assert r.dtype == np.dtype('<f8') and r.shape == () and float(r) == 29.97, r\n"
    "    b = z['betas']\n"
    "    assert b.dtype == np.dtype('<f4') and b.shape == (16,), b\n"
    "    assert np.array_equal(b, np.arange(16, dtype=np.float32) * np.float32(0.5))\n"
    "    j = z['pose_jaw']\n"
    "    assert j.dtype == np.dtype('<f8') and j.shape == (T, 3) and not j.any(), j\n"
    "    e = z['empty']\n"
    "    assert e.dtype == np.dtype('<f4') and e.shape == (0, 3), e\n"
    "    t = z['trans']\n"
    "    assert t.shape == (T, 3) and np.array_equal(t, np.arange(T * 3, dtype=np.float32).reshape(T, 3))\n"
    "print('numpy ok', path)\n";

static void run_check(const char *script, const char *script_name, const char *args) {
  char spath[256], cmd[1024];
  snprintf(spath, sizeof spath, "%s/%s", kx_test_tmpdir(), script_name);
  FILE *f = fopen(spath, "w");
  assert_non_null(f);
  fputs(script, f);
  fclose(f);
  snprintf(cmd, sizeof cmd, PY " '%s' %s", spath, args);
  int rc = system(cmd);
  if (rc != 0)
    fail_msg("numpy check failed: %s", cmd);
}

static void test_numpy_loads_kimodo_npz(void **state) {
  (void)state;
  kx_test_require_numpy();
  static const struct {
    int T, J, optional, extras, compress;
  } cases[] = {{7, 5, 0, 0, 0},    {7, 5, 1, 1, 0},    {7, 5, 1, 1, 1},
               {150, 77, 1, 0, 0}, {150, 77, 1, 0, 1}, {1, 22, 0, 1, 1}};
  for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
    kx_motion m;
    make_motion(&m, cases[c].T, cases[c].J, cases[c].optional, cases[c].extras, cases[c].compress);
    kx_mem_sink ms;
    export_mem(&ms, &m);
    char name[64], path[256], args[512];
    snprintf(name, sizeof name, "kimodo_%zu.npz", c);
    kx_test_save(name, ms.data, ms.len, path, sizeof path);
    snprintf(args, sizeof args, "'%s' %d %d %d %d", path, cases[c].T, cases[c].J, cases[c].optional,
             cases[c].extras);
    run_check(kimodo_check_py, "kimodo_check.py", args);
    kx_mem_sink_release(&ms);
    free_motion(&m);
  }
}

/* The same Kimodo arrays through the writer with zip64 forced on every record. */
static void test_numpy_loads_forced_zip64(void **state) {
  (void)state;
  kx_test_require_numpy();
  for (int compress = 0; compress < 2; compress++) {
    kx_motion m;
    make_motion(&m, 9, 4, 1, 1, compress);
    kx_mem_sink ms;
    kx_npz_writer w;
    kx_error err;
    kx_mem_sink_init(&ms);
    assert_int_equal(kx_npz_begin(&w, &ms.base, compress, &err), 0);
    w.zip.force_zip64 = 1;
    expect e[10];
    int n = expected_keys(9, 4, 1, 1, e);
    const void *data[10] = {m.local_rot_mats,      m.global_rot_mats, m.posed_joints,
                            m.root_positions,      m.smooth_root_pos, m.foot_contacts,
                            m.global_root_heading, m.extras[0].data,  m.extras[1].data,
                            m.extras[2].data};
    for (int k = 0; k < n; k++) {
      size_t bytes = e[k].descr[1] == 'f' ? 4 : 1;
      for (int d = 0; d < e[k].ndim; d++) bytes *= (size_t)e[k].shape[d];
      if (kx_npz_add(&w, e[k].name, e[k].descr, e[k].ndim, e[k].shape, data[k], bytes, &err))
        fail_msg("%s", err.message);
    }
    assert_int_equal(kx_npz_end(&w, &err), 0);
    kx_npz_release(&w);
    /* zip64 end record locator sits right before the 22-byte end record */
    assert_memory_equal(ms.data + ms.len - 22 - 20, "PK\6\7", 4);
    check_readback(&ms, 9, 4, 1, 1);

    char path[256], args[512];
    kx_test_save(compress ? "forced64_deflated.npz" : "forced64.npz", ms.data, ms.len, path,
                 sizeof path);
    snprintf(args, sizeof args, "'%s' 9 4 1 1", path);
    run_check(kimodo_check_py, "kimodo_check.py", args);
    kx_mem_sink_release(&ms);
    free_motion(&m);
  }
}

/* UTF-32LE of an ASCII string, n code units (zero padded), as numpy's '<U<n>' stores it. */
static void utf32(const char *s, uint8_t *out, size_t n) {
  memset(out, 0, n * 4);
  for (size_t i = 0; s[i] && i < n; i++) out[4 * i] = (uint8_t)s[i];
}

static void write_amass_like(kx_mem_sink *ms, int T, int compress) {
  kx_npz_writer w;
  kx_error err;
  kx_mem_sink_init(ms);
  assert_int_equal(kx_npz_begin(&w, &ms->base, compress, &err), 0);
  uint64_t t3[2] = {(uint64_t)T, 3}, b16[1] = {16}, e03[2] = {0, 3};
  float *trans = malloc((size_t)T * 3 * sizeof *trans);
  for (int i = 0; i < T * 3; i++) trans[i] = (float)i;
  uint8_t gender[7 * 4], smt[5 * 4];
  utf32("neutral", gender, 7);
  utf32("smplx", smt, 5);
  int64_t nb = 16;
  double fps = 29.97;
  float betas[16];
  for (int i = 0; i < 16; i++) betas[i] = (float)i * 0.5f;
  double *jaw = calloc((size_t)T * 3, sizeof *jaw);
  int rc = kx_npz_add(&w, "trans", "<f4", 2, t3, trans, (size_t)T * 12, &err) ||
           kx_npz_add(&w, "gender", "<U7", 0, NULL, gender, sizeof gender, &err) ||
           kx_npz_add(&w, "surface_model_type", "<U5", 0, NULL, smt, sizeof smt, &err) ||
           kx_npz_add(&w, "num_betas", "<i8", 0, NULL, &nb, 8, &err) ||
           kx_npz_add(&w, "mocap_frame_rate", "<f8", 0, NULL, &fps, 8, &err) ||
           kx_npz_add(&w, "betas", "<f4", 1, b16, betas, sizeof betas, &err) ||
           kx_npz_add(&w, "pose_jaw", "<f8", 2, t3, jaw, (size_t)T * 24, &err) ||
           kx_npz_add(&w, "empty", "<f4", 2, e03, NULL, 0, &err) || kx_npz_end(&w, &err);
  if (rc)
    fail_msg("%s", err.message);
  kx_npz_release(&w);
  free(trans);
  free(jaw);
}

static void test_amass_like_scalars(void **state) {
  (void)state;
  for (int compress = 0; compress < 2; compress++) {
    kx_mem_sink ms;
    write_amass_like(&ms, 11, compress);
    kx_npz z;
    kx_error err;
    assert_int_equal(kx_npz_read_mem(ms.data, ms.len, &z, &err), 0);
    const kx_npz_array *g = kx_npz_get(&z, "gender");
    assert_non_null(g);
    assert_string_equal(g->descr, "<U7");
    assert_int_equal(g->ndim, 0);
    assert_int_equal(g->itemsize, 28);
    assert_int_equal(g->nbytes, 28);
    assert_int_equal(((uint8_t *)g->data)[4], 'e');
    const kx_npz_array *n = kx_npz_get(&z, "num_betas");
    assert_non_null(n);
    assert_string_equal(n->descr, "<i8");
    int64_t v;
    memcpy(&v, n->data, 8);
    assert_int_equal(v, 16);
    const kx_npz_array *e = kx_npz_get(&z, "empty");
    assert_non_null(e);
    assert_int_equal(e->nbytes, 0);
    assert_int_equal(e->shape[0], 0);
    kx_npz_free(&z);

    {
      kx_test_require_numpy();
      char path[256], args[512];
      kx_test_save(compress ? "amass_deflated.npz" : "amass.npz", ms.data, ms.len, path,
                   sizeof path);
      snprintf(args, sizeof args, "'%s' 11", path);
      run_check(amass_check_py, "amass_check.py", args);
    }
    kx_mem_sink_release(&ms);
  }
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_export_readback),
      cmocka_unit_test(test_compressed_is_smaller),
      cmocka_unit_test(test_export_propagates_sink_error),
      cmocka_unit_test(test_writer_rejects_bad_arguments),
      cmocka_unit_test(test_numpy_loads_kimodo_npz),
      cmocka_unit_test(test_numpy_loads_forced_zip64),
      cmocka_unit_test(test_amass_like_scalars),
  };
  return cmocka_run_group_tests(tests, kx_test_tmpdir_setup, kx_test_tmpdir_teardown);
}
