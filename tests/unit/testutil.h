/* Small helpers shared by the cmocka programs: test data, a scratch folder, files, numpy. */
#ifndef KX_TESTUTIL_H
#define KX_TESTUTIL_H

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define KX_TEST_PY "/usr/bin/python3" /* Debian's python, the one with numpy */

static inline const char *kx_test_data_dir(void) {
  const char *d = getenv("KX_TEST_DATA");
  return d ? d : "tests/data";
}

static inline int kx_test_have_numpy(void) {
  return access(KX_TEST_PY, X_OK) == 0 && system(KX_TEST_PY " -c 'import numpy' 2>/dev/null") == 0;
}

/* numpy checks fail without numpy, never pass by not running (needs cmocka.h first). */
#define kx_test_require_numpy()                                                      \
  do {                                                                               \
    if (!kx_test_have_numpy())                                                       \
      fail_msg("/usr/bin/python3 with numpy is required (scripts/setup.sh installs " \
               "python3-numpy)");                                                    \
  } while (0)

static inline int kx_test_in_ci(void) {
  const char *ci = getenv("CI");
  return ci && strcmp(ci, "true") == 0;
}

/* Skips the test, saying why (ctest sees "[  SKIPPED ]"); under CI=true a skip is a failure:
 * the CI machine can run everything. */
#define kx_test_skip(reason)                                              \
  do {                                                                    \
    if (kx_test_in_ci())                                                  \
      fail_msg("skipped under CI=true, where it must run: %s", (reason)); \
    print_message("SKIPPED: %s\n", (reason));                             \
    skip();                                                               \
  } while (0)

/* The program's scratch folder, made by kx_test_tmpdir_setup (a cmocka group setup). */
static inline char *kx_test_tmpdir(void) {
  static char dir[64];
  return dir;
}

static inline int kx_test_tmpdir_setup(void **state) {
  (void)state;
  strcpy(kx_test_tmpdir(), "/tmp/kx-test-XXXXXX");
  return mkdtemp(kx_test_tmpdir()) ? 0 : -1;
}

static inline int kx_test_tmpdir_teardown(void **state) {
  (void)state;
  char cmd[128];
  snprintf(cmd, sizeof cmd, "rm -rf '%s'", kx_test_tmpdir());
  return system(cmd) == 0 ? 0 : -1;
}

/* Writes data to <tmpdir>/name and returns the path in `path`. */
static inline void kx_test_save(const char *name, const void *data, size_t len, char *path,
                                size_t cap) {
  snprintf(path, cap, "%s/%s", kx_test_tmpdir(), name);
  FILE *f = fopen(path, "wb");
  if (!f)
    fail_msg("cannot create %s", path);
  assert_int_equal(fwrite(data, 1, len, f), len);
  fclose(f);
}

/* The whole file, NUL-terminated; fails the test when it cannot be read. */
static inline void *kx_test_slurp(const char *path, size_t *len) {
  FILE *f = fopen(path, "rb");
  if (!f)
    fail_msg("cannot open %s (set KX_TEST_DATA)", path);
  fseek(f, 0, SEEK_END);
  long n = ftell(f);
  fseek(f, 0, SEEK_SET);
  char *buf = malloc((size_t)n + 1);
  assert_non_null(buf);
  assert_int_equal(fread(buf, 1, (size_t)n, f), (size_t)n);
  buf[n] = 0;
  fclose(f);
  *len = (size_t)n;
  return buf;
}

/* A growing byte string (frames built piece by piece); free(buf) when done. */
typedef struct {
  uint8_t *buf;
  size_t len;
} bytes;

static inline void append(bytes *b, const void *p, size_t n) {
  b->buf = realloc(b->buf, b->len + n + 1);
  assert_non_null(b->buf);
  memcpy(b->buf + b->len, p, n);
  b->len += n;
}

#endif
