/* The npz reader: the real Kimodo example files, files numpy writes itself (savez,
 * savez_compressed, an unseekable stream with data descriptors, npy versions 2.0/3.0), header
 * dict variants, refusals (object arrays), and hostile input (other layouts: test_npy_native.c):
 * every truncation and many corruptions must give an error or a valid result, never a read
 * outside the buffer (run under ASan to mean it). Hand-made zips: test_npz_read_zip.c. */
#include <errno.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>
#include <zlib.h>

#include "import/npz_read.h"
#include "export/npz_writer.h"
#include "export/zip.h"
#include "testutil.h"

#define PY KX_TEST_PY


/* One array as numpy describes it: "<file> <key> <descr> <shape,> <crc32> <nbytes>". */
typedef struct np_desc {
  char file[64], key[64], descr[16], shape[128];
  unsigned long crc;
  size_t nbytes;
} np_desc;

/* Runs a Python script (written to kx_test_tmpdir()) whose stdout lines are np_desc records. */
static int run_describe(const char *script, const char *args, np_desc *out, int cap) {
  char spath[256], cmd[8192];
  snprintf(spath, sizeof spath, "%s/describe.py", kx_test_tmpdir());
  FILE *f = fopen(spath, "w");
  assert_non_null(f);
  fputs(script, f);
  fclose(f);
  snprintf(cmd, sizeof cmd, PY " '%s' %s", spath, args);
  FILE *p = popen(cmd, "r");
  assert_non_null(p);
  int n = 0;
  while (n < cap && fscanf(p, "%63s %63s %15s %127s %lu %zu", out[n].file, out[n].key, out[n].descr,
                           out[n].shape, &out[n].crc, &out[n].nbytes) == 6)
    n++;
  assert_int_equal(pclose(p), 0);
  return n;
}

static const char describe_py[] =
    "import sys, zlib, numpy as np\n"
    "for path in sys.argv[1:]:\n"
    "    with np.load(path, allow_pickle=False) as z:\n"
    "        for k in z.files:\n"
    "            a = z[k]\n"
    "            s = ','.join(str(d) for d in a.shape) or '-'\n"
    "            print(path.split('/')[-1], k, a.dtype.str, s, zlib.crc32(a.tobytes()), a.nbytes)\n";

static void shape_str(const kx_npz_array *a, char *buf, size_t cap) {
  size_t k = 0;
  buf[0] = '\0';
  for (int d = 0; d < a->ndim; d++)
    k += (size_t)snprintf(buf + k, cap - k, d ? ",%llu" : "%llu", (unsigned long long)a->shape[d]);
  if (a->ndim == 0)
    snprintf(buf, cap, "-");
}

/* Every array of the file equals numpy's view of it: order, dtype, shape, bytes. */
static void compare_with_numpy(const char *path, const kx_npz *z, const np_desc *d, int nd) {
  const char *base = strrchr(path, '/') ? strrchr(path, '/') + 1 : path;
  int k = 0;
  for (int i = 0; i < nd; i++) {
    if (strcmp(d[i].file, base) != 0)
      continue;
    assert_true(k < z->n);
    const kx_npz_array *a = &z->arrays[k++];
    char s[128];
    shape_str(a, s, sizeof s);
    assert_string_equal(a->name, d[i].key);
    assert_string_equal(a->descr, d[i].descr);
    assert_string_equal(s, d[i].shape);
    assert_int_equal(a->nbytes, d[i].nbytes);
    assert_int_equal(crc32_z(0, a->data, a->nbytes), d[i].crc);
  }
  assert_int_equal(k, z->n);
}

static const struct {
  const char *name;
  uint64_t T, J;
} examples[] = {
    {"soma-01_single_text_prompt", 150, 30},
    {"soma-03_full_body_keyframes", 150, 30},
    {"soma-05_root_path", 300, 30},
    {"soma-07_mixed_constraints", 152, 30},
    {"g1-01_single_text_prompt", 150, 34},
    {"g1-03_full_body_keyframes", 150, 34},
    {"g1-05_root_path", 181, 34},
    {"g1-07_text_terrain", 105, 34},
};

static void test_kimodo_examples(void **state) {
  (void)state;
  char paths[8][512];
  for (size_t i = 0; i < 8; i++) {
    snprintf(paths[i], sizeof paths[i], "%s/examples/%s/motion.npz", kx_test_data_dir(),
             examples[i].name);
    kx_npz z;
    kx_error err;
    if (kx_npz_read_file(paths[i], &z, &err) != 0)
      fail_msg("%s: %s", paths[i], err.message);
    assert_int_equal(z.n, 3);
    const kx_npz_array *pj = kx_npz_get(&z, "posed_joints");
    const kx_npz_array *gr = kx_npz_get(&z, "global_rot_mats");
    const kx_npz_array *fc = kx_npz_get(&z, "foot_contacts");
    assert_non_null(pj);
    assert_non_null(gr);
    assert_non_null(fc);
    assert_null(kx_npz_get(&z, "local_rot_mats"));
    assert_string_equal(pj->descr, "<f4");
    assert_int_equal(pj->ndim, 3);
    assert_int_equal(pj->shape[0], examples[i].T);
    assert_int_equal(pj->shape[1], examples[i].J);
    assert_int_equal(pj->shape[2], 3);
    assert_int_equal(pj->itemsize, 4);
    assert_int_equal(pj->nbytes, examples[i].T * examples[i].J * 3 * 4);
    assert_int_equal(gr->ndim, 4);
    assert_int_equal(gr->shape[0], examples[i].T);
    assert_int_equal(gr->shape[3], 3);
    assert_string_equal(fc->descr, "|b1");
    assert_int_equal(fc->shape[1], 4);
    const uint8_t *b = fc->data;
    for (size_t k = 0; k < fc->nbytes; k++) assert_true(b[k] <= 1);
    kx_npz_free(&z);
  }
  kx_test_require_numpy();
  np_desc d[64];
  /* describe prints only the basename (motion.npz): compare file by file */
  for (size_t i = 0; i < 8; i++) {
    char one[600];
    snprintf(one, sizeof one, "'%.590s'", paths[i]);
    int nd = run_describe(describe_py, one, d, 64);
    assert_int_equal(nd, 3);
    kx_npz z;
    kx_error err;
    assert_int_equal(kx_npz_read_file(paths[i], &z, &err), 0);
    compare_with_numpy(paths[i], &z, d, nd);
    kx_npz_free(&z);
  }
}

/* Files numpy writes: savez (stored, zip64 local extras), savez_compressed (deflate),
 * savez_compressed into an unseekable stream (data descriptors), npy 2.0 / 3.0 members. */
static const char make_py[] =
    "import sys, io, zipfile, numpy as np, warnings\n"
    "warnings.simplefilter('ignore')\n"
    "d = sys.argv[1]\n"
    "arrs = dict(\n"
    "    f4=np.arange(60, dtype='<f4').reshape(3, 4, 5) * np.float32(0.25),\n"
    "    f8=np.linspace(-1, 1, 7),\n"
    "    i8=np.array(16, dtype='<i8'),\n"
    "    b1=np.arange(10) % 3 == 0,\n"
    "    gender=np.array('neutral'),\n"
    "    u1=np.array([[1, 2], [3, 250]], dtype=np.uint8),\n"
    "    i4=np.array([-1, 0, 7], dtype='<i4'),\n"
    "    empty=np.zeros((0, 3), dtype='<f4'),\n"
    "    big=np.sin(np.arange(300000, dtype='<f4')),\n"
    ")\n"
    "np.savez(d + '/savez.npz', **arrs)\n"
    "np.savez_compressed(d + '/savez_compressed.npz', **arrs)\n"
    "class Unseekable:\n"
    "    def __init__(self, f): self.f = f\n"
    "    def write(self, b): return self.f.write(b)\n"
    "    def flush(self): self.f.flush()\n"
    "    def read(self, n=-1): raise OSError('write only')  # numpy wants a file-like\n"
    "with open(d + '/unseekable.npz', 'wb') as f:\n"
    "    np.savez_compressed(Unseekable(f), **arrs)\n"
    "with zipfile.ZipFile(d + '/versions.npz', 'w') as z:\n"
    "    for v, k in (((1, 0), 'f4'), ((2, 0), 'f8'), ((3, 0), 'gender')):\n"
    "        b = io.BytesIO(); np.lib.format.write_array(b, arrs[k], version=v)\n"
    "        z.writestr('v%d_%s.npy' % (v[0], k), b.getvalue())\n"
    "np.savez(d + '/fortran.npz', a=np.asfortranarray(np.arange(6.).reshape(2, 3)))\n"
    "np.savez(d + '/bigendian.npz', a=np.arange(4, dtype='>f4'))\n"

    "np.savez(d + '/object.npz', a=np.array([1, 'x'], dtype=object))\n";

static void make_numpy_files(void) {
  static int made;
  if (made)
    return;
  char spath[256], cmd[512];
  snprintf(spath, sizeof spath, "%s/make.py", kx_test_tmpdir());
  FILE *f = fopen(spath, "w");
  assert_non_null(f);
  fputs(make_py, f);
  fclose(f);
  snprintf(cmd, sizeof cmd, PY " '%s' '%s'", spath, kx_test_tmpdir());
  assert_int_equal(system(cmd), 0);
  made = 1;
}

static void test_numpy_written_files(void **state) {
  (void)state;
  kx_test_require_numpy();
  make_numpy_files();
  const char *files[] = {"savez.npz", "savez_compressed.npz", "unseekable.npz", "versions.npz"};
  char args[1024] = "";
  for (int i = 0; i < 4; i++) {
    size_t k = strlen(args);
    snprintf(args + k, sizeof args - k, " '%s/%s'", kx_test_tmpdir(), files[i]);
  }
  np_desc d[64];
  int nd = run_describe(describe_py, args, d, 64);
  assert_int_equal(nd, 9 * 3 + 3);
  for (int i = 0; i < 4; i++) {
    char path[256];
    snprintf(path, sizeof path, "%s/%s", kx_test_tmpdir(), files[i]);
    kx_npz z;
    kx_error err;
    if (kx_npz_read_file(path, &z, &err) != 0)
      fail_msg("%s: %s", path, err.message);
    compare_with_numpy(path, &z, d, nd);
    if (i < 3) {
      const kx_npz_array *g = kx_npz_get(&z, "gender");
      assert_non_null(g);
      assert_string_equal(g->descr, "<U7");
      assert_int_equal(g->ndim, 0);
      assert_int_equal(g->itemsize, 28);
    }
    kx_npz_free(&z);
  }
}

static void expect_refused(const char *file, const char *needle) {
  char path[256];
  snprintf(path, sizeof path, "%s/%s", kx_test_tmpdir(), file);
  kx_npz z;
  kx_error err;
  kx_error_clear(&err);
  assert_int_equal(kx_npz_read_file(path, &z, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  if (strstr(err.message, needle) == NULL)
    fail_msg("%s: message '%s' lacks '%s'", file, err.message, needle);
  assert_null(z.arrays);
  assert_int_equal(z.n, 0);
}

static void test_refusals(void **state) {
  (void)state;
  kx_test_require_numpy();
  make_numpy_files();
  expect_refused("object.npz", "dtype");
  expect_refused("object.npz", "a.npy");
}

static void test_read_file_errors(void **state) {
  (void)state;
  kx_npz z;
  kx_error err;
  assert_int_equal(kx_npz_read_file("/nonexistent/kx/motion.npz", &z, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "/nonexistent/kx/motion.npz"));
  assert_non_null(strstr(err.message, strerror(ENOENT)));
  assert_int_equal(kx_npz_read_file(kx_test_tmpdir(), &z, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_int_equal(kx_npz_read_mem((const uint8_t *)"", 0, &z, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
}

/* ---- handcrafted npy headers ------------------------------------------ */

/* A one-member npz whose .npy is `text` as the header dict and `nbytes` data bytes. */
static void npz_with_header_c(kx_mem_sink *ms, int version, const char *text, size_t nbytes,
                              int compress) {
  size_t tl = strlen(text), pre = version == 1 ? 10 : 12;
  size_t hl = tl + 1, total = pre + hl + nbytes;
  uint8_t *npy = calloc(1, total);
  assert_non_null(npy);
  memcpy(npy, "\x93NUMPY", 6);
  npy[6] = (uint8_t)version;
  for (size_t i = 0; i < pre - 8; i++) /* u16 (v1) or u32 (v2, v3) little-endian */
    npy[8 + i] = (uint8_t)(hl >> (8 * i));
  memcpy(npy + pre, text, tl);
  npy[pre + tl] = '\n';
  for (size_t i = 0; i < nbytes; i++) npy[pre + hl + i] = (uint8_t)i;
  kx_zip_writer z;
  kx_error err;
  kx_mem_sink_init(ms);
  assert_int_equal(kx_zip_begin(&z, &ms->base, &err), 0);
  kx_zip_piece piece = {npy, total, 0};
  assert_int_equal(kx_zip_add(&z, "x.npy", compress, &piece, 1, &err), 0);
  assert_int_equal(kx_zip_end(&z, &err), 0);
  kx_zip_release(&z);
  free(npy);
}

static void npz_with_header(kx_mem_sink *ms, int version, const char *text, size_t nbytes) {
  npz_with_header_c(ms, version, text, nbytes, 0);
}

static void test_header_variants(void **state) {
  (void)state;
  static const struct {
    int version;
    const char *text;
    size_t nbytes;
    int ok;
    int ndim;
  } cases[] = {
      {1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }", 24, 1, 2},
      {1, "{'shape': (2,), 'fortran_order': False, 'descr': '<f4'}", 8, 1, 1},
      {1, "{\"descr\": \"<f8\", \"fortran_order\": False, \"shape\": ()}   ", 8, 1, 0},
      {2, "{'descr':'|b1','fortran_order':False,'shape':(4,1,)}", 4, 1, 2},
      {3, "{'descr': '<U3', 'fortran_order': False, 'shape': (2,), }", 24, 1, 1},
      {1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2), }", 8, 0, 0},
      {1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }", 20, 0, 0},
      {1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }", 28, 0, 0},
      {1, "{'descr': '<f4', 'shape': (2,), }", 8, 0, 0},
      {1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), 'x': 1}", 8, 0, 0},
      {1, "{'descr': '<f4', 'descr': '<f4', 'fortran_order': False, 'shape': (2,)}", 8, 0, 0},
      {1, "{'descr': '<f4', 'fortran_order': True, 'shape': (2,), }", 8, 1, 1},
      {1, "{'descr': '<f4', 'fortran_order': False, 'shape': (-2,), }", 8, 0, 0},
      {1, "{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (2,), }", 8, 0, 0},
      {1, "{'descr': '|O', 'fortran_order': False, 'shape': (2,), }", 16, 0, 0},
      {1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), } x", 8, 0, 0},
      {1, "{'descr': '<f4', 'fortran_order': False, 'shape': (1,1,1,1,1,1,1,1,1), }", 4, 0, 0},
      {1, "{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999999999999,), }", 8, 0, 0},
      {1, "{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967296), }", 0, 0, 0},
      {1, "{'descr': '<f4', 'fortran_order': False, 'shape': (2,)", 8, 0, 0},
      {1, "{'descr': '<f4x', 'fortran_order': False, 'shape': (2,), }", 8, 0, 0},
      {1, "{'descr': 'averyveryverylongdescr', 'fortran_order': False, 'shape': (2,), }", 8, 0, 0},
      {1, "", 0, 0, 0},
  };
  for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
    kx_mem_sink ms;
    npz_with_header(&ms, cases[c].version, cases[c].text, cases[c].nbytes);
    kx_npz z;
    kx_error err;
    int rc = kx_npz_read_mem(ms.data, ms.len, &z, &err);
    if ((rc == 0) != cases[c].ok)
      fail_msg("case %zu (%s): rc %d %s", c, cases[c].text, rc, rc ? err.message : "");
    if (rc == 0) {
      assert_int_equal(z.n, 1);
      assert_string_equal(z.arrays[0].name, "x");
      assert_int_equal(z.arrays[0].ndim, cases[c].ndim);
      assert_int_equal(z.arrays[0].nbytes, cases[c].nbytes);
      const uint8_t *d = z.arrays[0].data;
      for (size_t i = 0; i < cases[c].nbytes; i++) assert_int_equal(d[i], (uint8_t)i);
      kx_npz_free(&z);
    } else {
      assert_int_equal(err.code, KX_E_BAD_REQUEST);
      assert_non_null(strstr(err.message, "x.npy"));
    }
    kx_mem_sink_release(&ms);
  }
}

/* ---- hostile input ----------------------------------------------------- */

static void small_npz(kx_mem_sink *ms, int compress, int force64) {
  kx_npz_writer w;
  kx_error err;
  kx_mem_sink_init(ms);
  assert_int_equal(kx_npz_begin(&w, &ms->base, compress, &err), 0);
  w.zip.force_zip64 = force64;
  float f[12];
  for (int i = 0; i < 12; i++) f[i] = (float)i;
  uint8_t b[4] = {1, 0, 0, 1};
  uint64_t s34[2] = {3, 4}, s4[1] = {4};
  assert_int_equal(kx_npz_add(&w, "f", "<f4", 2, s34, f, sizeof f, &err), 0);
  assert_int_equal(kx_npz_add(&w, "b", "|b1", 1, s4, b, 4, &err), 0);
  assert_int_equal(kx_npz_end(&w, &err), 0);
  kx_npz_release(&w);
}

/* Reads from a private copy of exactly len bytes, so ASan sees any overrun. */
static int read_copy(const uint8_t *src, size_t len, kx_error *err) {
  uint8_t *buf = malloc(len ? len : 1);
  assert_non_null(buf);
  memcpy(buf, src, len);
  kx_npz z;
  int rc = kx_npz_read_mem(buf, len, &z, err);
  if (rc == 0) {
    /* whatever was accepted is internally consistent */
    for (int i = 0; i < z.n; i++) {
      uint64_t n = z.arrays[i].itemsize;
      for (int d = 0; d < z.arrays[i].ndim; d++) n *= z.arrays[i].shape[d];
      assert_int_equal(n, z.arrays[i].nbytes);
    }
    kx_npz_free(&z);
  } else {
    assert_true(err->code == KX_E_BAD_REQUEST || err->code == KX_E_INTERNAL);
    assert_true(err->message[0] != '\0');
  }
  free(buf);
  return rc;
}

/* Every message of kx_npz_read_file starts with "PATH: ", the bad-file ones included. */
static void test_read_file_messages_start_with_path(void **state) {
  (void)state;
  kx_npz z;
  kx_error err;
  char path[256], want[300];
  const char junk[] = "this is not a zip file at all";
  kx_test_save("prefix_junk.npz", junk, sizeof junk, path, sizeof path);
  snprintf(want, sizeof want, "%s: npz: ", path);
  assert_int_equal(kx_npz_read_file(path, &z, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  if (strncmp(err.message, want, strlen(want)) != 0)
    fail_msg("message '%s' does not start with '%s'", err.message, want);
  assert_int_equal(kx_npz_read_file("/nonexistent/kx/motion.npz", &z, &err), -1);
  assert_true(strncmp(err.message, "/nonexistent/kx/motion.npz: ", 28) == 0);
  kx_mem_sink ms;
  npz_with_header(&ms, 1, "{'descr': '|O', 'fortran_order': False, 'shape': (2,), }", 16);
  kx_test_save("prefix_object.npz", ms.data, ms.len, path, sizeof path);
  kx_mem_sink_release(&ms);
  snprintf(want, sizeof want, "%s: npz member 'x.npy': ", path);
  assert_int_equal(kx_npz_read_file(path, &z, &err), -1);
  if (strncmp(err.message, want, strlen(want)) != 0)
    fail_msg("message '%s' does not start with '%s'", err.message, want);
}

/* An inflated member's array stays where inflate put it, past the .npy header (no copy);
 * numpy-style padding keeps it aligned, and an oddly padded header is moved to be so. */
static void test_inflated_data_in_place(void **state) {
  (void)state;
  const size_t align = _Alignof(max_align_t);
  for (int compress = 0; compress < 2; compress++) {
    kx_mem_sink ms;
    small_npz(&ms, compress, 0);
    kx_npz z;
    kx_error err;
    assert_int_equal(kx_npz_read_mem(ms.data, ms.len, &z, &err), 0);
    const kx_npz_array *f = kx_npz_get(&z, "f");
    assert_non_null(f);
    assert_int_equal((uintptr_t)f->data % align, 0);
    const float *v = f->data;
    for (int i = 0; i < 12; i++) assert_true(v[i] == (float)i);
    for (int i = 0; i < z.n; i++) {
      const char *d = z.arrays[i].data, *a = z.arrays[i].alloc;
      if (compress) { /* data past a 64-byte-padded header, inside the inflate buffer */
        assert_true(d > a);
        assert_int_equal((size_t)(d - a) % 64, 0);
      } else { /* a stored member is copied out of the file buffer */
        assert_ptr_equal(d, a);
      }
    }
    kx_npz_free(&z);
    kx_mem_sink_release(&ms);
  }
  /* header + magic = 10 + 51 bytes: not a multiple of the alignment */
  kx_mem_sink ms;
  const char *text = "{'descr': '<f4', 'fortran_order': False, 'shape': (4,)}";
  npz_with_header_c(&ms, 1, text, 16, 1);
  assert_true((10 + strlen(text) + 1) % align != 0);
  kx_npz z;
  kx_error err;
  assert_int_equal(kx_npz_read_mem(ms.data, ms.len, &z, &err), 0);
  assert_int_equal((uintptr_t)z.arrays[0].data % align, 0);
  const uint8_t *b = z.arrays[0].data;
  for (int i = 0; i < 16; i++) assert_int_equal(b[i], i);
  kx_npz_free(&z);
  kx_mem_sink_release(&ms);
}

static void test_truncations_fail(void **state) {
  (void)state;
  for (int mode = 0; mode < 4; mode++) {
    kx_mem_sink ms;
    small_npz(&ms, mode & 1, mode >> 1);
    kx_error err;
    assert_int_equal(read_copy(ms.data, ms.len, &err), 0);
    for (size_t n = 0; n < ms.len; n++)
      if (read_copy(ms.data, n, &err) == 0)
        fail_msg("mode %d: accepted a file truncated to %zu of %zu bytes", mode, n, ms.len);
    /* a prefix cut off the front shifts every offset: refused too */
    for (size_t n = 1; n < ms.len; n++)
      assert_int_equal(read_copy(ms.data + n, ms.len - n, &err), -1);
    kx_mem_sink_release(&ms);
  }
}

static void test_corruptions_do_not_crash(void **state) {
  (void)state;
  for (int mode = 0; mode < 4; mode++) {
    kx_mem_sink ms;
    small_npz(&ms, mode & 1, mode >> 1);
    uint8_t *buf = malloc(ms.len);
    assert_non_null(buf);
    kx_error err;
    /* every byte, several values */
    static const uint8_t vals[] = {0x00, 0xFF, 0x01, 0x80, 0x7F};
    for (size_t i = 0; i < ms.len; i++)
      for (size_t v = 0; v < sizeof vals; v++) {
        memcpy(buf, ms.data, ms.len);
        if (buf[i] == vals[v])
          continue;
        buf[i] = vals[v];
        (void)read_copy(buf, ms.len, &err);
      }
    /* random multi-byte damage, fixed seed */
    uint32_t seed = 12345u + (uint32_t)mode;
    for (int it = 0; it < 3000; it++) {
      memcpy(buf, ms.data, ms.len);
      int hits = 1 + it % 4;
      for (int h = 0; h < hits; h++) {
        seed = seed * 1103515245u + 12345u;
        size_t at = (seed >> 8) % ms.len;
        seed = seed * 1103515245u + 12345u;
        buf[at] = (uint8_t)(seed >> 16);
      }
      (void)read_copy(buf, ms.len, &err);
    }
    /* a flipped data byte is caught by the CRC (the array data is the member's tail) */
    memcpy(buf, ms.data, ms.len);
    if (mode == 0) {
      buf[30 + 5 + 128] ^= 1; /* local header, "f.npy", npy header, first data byte */
      assert_int_equal(read_copy(buf, ms.len, &err), -1);
      assert_non_null(strstr(err.message, "CRC"));
      assert_non_null(strstr(err.message, "f.npy"));
    }
    free(buf);
    kx_mem_sink_release(&ms);
  }
}

static void put32(uint8_t *p, uint32_t v) {
  for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}

/* Lies in the directory: a huge uncompressed size for a deflated member, a member count
 * larger than the directory can hold, a zip64 locator pointing outside the file. */
static void test_lying_directories(void **state) {
  (void)state;
  kx_mem_sink ms;
  small_npz(&ms, 1, 0);
  uint8_t *buf = malloc(ms.len);
  kx_error err;
  size_t eocd = ms.len - 22;
  assert_non_null(buf);
  memcpy(buf, ms.data, ms.len);
  size_t cd = (size_t)(buf[eocd + 16] | buf[eocd + 17] << 8 | buf[eocd + 18] << 16 |
                       (uint32_t)buf[eocd + 19] << 24);
  put32(buf + cd + 24, 0xFFFFFFF0u); /* usize of the first member */
  assert_int_equal(read_copy(buf, ms.len, &err), -1);
  assert_non_null(strstr(err.message, "f.npy"));

  memcpy(buf, ms.data, ms.len);
  buf[eocd + 8] = buf[eocd + 10] = 0xF0; /* 0xF0 + 256*0 entries: not in the directory */
  assert_int_equal(read_copy(buf, ms.len, &err), -1);

  memcpy(buf, ms.data, ms.len);
  put32(buf + cd + 42, 0x7FFFFFF0u); /* local header offset far outside */
  assert_int_equal(read_copy(buf, ms.len, &err), -1);
  kx_mem_sink_release(&ms);
  free(buf);

  small_npz(&ms, 0, 1); /* with zip64 records */
  buf = malloc(ms.len);
  memcpy(buf, ms.data, ms.len);
  size_t loc = ms.len - 22 - 20;
  assert_memory_equal(buf + loc, "PK\6\7", 4);
  put32(buf + loc + 8, 0xFFFFFF00u);
  assert_int_equal(read_copy(buf, ms.len, &err), -1);
  memcpy(buf, ms.data, ms.len);
  size_t z64 = loc - 56;
  put32(buf + z64 + 32, 1000000); /* entries */
  assert_int_equal(read_copy(buf, ms.len, &err), -1);
  kx_mem_sink_release(&ms);
  free(buf);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_kimodo_examples),
      cmocka_unit_test(test_numpy_written_files),
      cmocka_unit_test(test_refusals),
      cmocka_unit_test(test_read_file_errors),
      cmocka_unit_test(test_read_file_messages_start_with_path),
      cmocka_unit_test(test_inflated_data_in_place),
      cmocka_unit_test(test_header_variants),
      cmocka_unit_test(test_truncations_fail),
      cmocka_unit_test(test_corruptions_do_not_crash),
      cmocka_unit_test(test_lying_directories),
  };
  return cmocka_run_group_tests(tests, kx_test_tmpdir_setup, kx_test_tmpdir_teardown);
}
