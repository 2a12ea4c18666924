/* npy_native.c through the reader: members numpy writes in Fortran order or big-endian
 * come out C order and little-endian (Kimodo's converter stores Fortran-order
 * root_positions), complex numbers half by half, '=' as the writer's order. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include <cmocka.h>

#include "import/npz_read.h"
#include "testutil.h"

static const char make_py[] =
    "import sys, numpy as np\n"
    "d = sys.argv[1]\n"
    "np.savez(d + '/fortran.npz', a=np.asfortranarray(np.arange(6.).reshape(2, 3)))\n"
    "np.savez(d + '/bigendian.npz', a=np.arange(4, dtype='>f4'))\n"
    "np.savez(d + '/fortran3.npz', a=np.asfortranarray(np.arange(24, dtype='>i2').reshape(2, 3, "
    "4)), b=np.arange(3, dtype='>c8') * (1 + 2j), c=np.asfortranarray(np.zeros((0, 3))))\n";

static void make_files(void) {
  char spath[256], cmd[512];
  snprintf(spath, sizeof spath, "%s/make_native.py", kx_test_tmpdir());
  FILE *f = fopen(spath, "w");
  assert_non_null(f);
  fputs(make_py, f);
  fclose(f);
  snprintf(cmd, sizeof cmd, KX_TEST_PY " '%s' '%s'", spath, kx_test_tmpdir());
  assert_int_equal(system(cmd), 0);
}

static kx_npz read_tmp(const char *file) {
  char path[256];
  snprintf(path, sizeof path, "%s/%s", kx_test_tmpdir(), file);
  kx_npz z;
  kx_error err;
  if (kx_npz_read_file(path, &z, &err) != 0)
    fail_msg("%s: %s", file, err.message);
  return z;
}

/* Fortran order and big-endian bytes, which numpy writes and reads, come out C order and
 * little-endian (Kimodo's converter stores Fortran-order root_positions). */
static void test_other_layouts(void **state) {
  (void)state;
  kx_test_require_numpy();
  make_files();
  kx_npz z = read_tmp("fortran.npz");
  const kx_npz_array *a = kx_npz_get(&z, "a");
  assert_string_equal(a->descr, "<f8");
  assert_int_equal(a->fortran_order, 0);
  for (int i = 0; i < 6; i++) assert_true(((const double *)a->data)[i] == i);
  kx_npz_free(&z);
  z = read_tmp("bigendian.npz");
  a = kx_npz_get(&z, "a");
  assert_string_equal(a->descr, "<f4");
  for (int i = 0; i < 4; i++) assert_true(((const float *)a->data)[i] == (float)i);
  kx_npz_free(&z);
  z = read_tmp("fortran3.npz");
  a = kx_npz_get(&z, "a");
  assert_string_equal(a->descr, "<i2");
  assert_int_equal(a->ndim, 3);
  for (int i = 0; i < 24; i++) assert_int_equal(((const int16_t *)a->data)[i], i);
  a = kx_npz_get(&z, "b"); /* complex: each half swapped on its own */
  assert_string_equal(a->descr, "<c8");
  for (int i = 0; i < 3; i++) {
    assert_true(((const float *)a->data)[2 * i] == (float)i);
    assert_true(((const float *)a->data)[2 * i + 1] == (float)(2 * i));
  }
  a = kx_npz_get(&z, "c"); /* empty: nothing to reorder */
  assert_int_equal(a->nbytes, 0);
  assert_int_equal(a->fortran_order, 0);
  kx_npz_free(&z);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_other_layouts),
  };
  return cmocka_run_group_tests(tests, kx_test_tmpdir_setup, kx_test_tmpdir_teardown);
}
