/* Token files (the daemon's and the CLI's one rule) and the constant-time comparison. */
#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmocka.h>

#include "testutil.h"
#include "token.h"

/* Writes `len` bytes to a scratch file and reads the token back; returns the call's result. */
static int read_bytes(const char *name, const char *data, size_t len, char *tok, kx_error *err) {
  char path[256];
  kx_test_save(name, data, len, path, sizeof path);
  kx_error_clear(err);
  memset(tok, 'Z', KX_TOKEN_MAX);
  return kx_token_read_file(path, tok, err);
}

static int read_str(const char *name, const char *data, char *tok, kx_error *err) {
  return read_bytes(name, data, strlen(data), tok, err);
}

static void expect_token(const char *data, const char *want) {
  char tok[KX_TOKEN_MAX];
  kx_error err;
  if (read_str("ok.token", data, tok, &err) != 0)
    fail_msg("token file \"%s\": %s", data, err.message);
  assert_string_equal(tok, want);
}

static void expect_refused(const char *name, const char *data, size_t len, kx_code code,
                           const char *words) {
  char tok[KX_TOKEN_MAX];
  kx_error err;
  assert_int_equal(read_bytes(name, data, len, tok, &err), -1);
  assert_int_equal(err.code, code);
  if (strstr(err.message, name) == NULL || strstr(err.message, words) == NULL)
    fail_msg("message \"%s\" should name %s and say \"%s\"", err.message, name, words);
}

static void test_first_line(void **state) {
  (void)state;
  expect_token("s3cret\n", "s3cret");
  expect_token("s3cret", "s3cret");         /* no newline at the end */
  expect_token("s3cret\r\n", "s3cret");     /* written on Windows */
  expect_token("s3cret \t \r\n", "s3cret"); /* trailing blanks */
  expect_token("  s3 cret\n", "  s3 cret"); /* leading and inner blanks stay */
  expect_token("first\nsecond\n", "first"); /* only the first line */
  expect_token("a\rb\n", "a\rb");           /* a lone CR does not end the line */
  expect_token("caf\xc3\xa9 \xf0\x9f\x94\x91\n", "caf\xc3\xa9 \xf0\x9f\x94\x91"); /* UTF-8 */
}

static void test_length_limit(void **state) {
  (void)state;
  char buf[KX_TOKEN_MAX + 2000];
  char tok[KX_TOKEN_MAX];
  kx_error err;
  /* KX_TOKEN_MAX - 1 bytes is the longest token; blanks after it do not count. */
  memset(buf, 'x', KX_TOKEN_MAX - 1);
  memset(buf + KX_TOKEN_MAX - 1, ' ', 1000);
  buf[KX_TOKEN_MAX - 1 + 1000] = '\n';
  assert_int_equal(read_bytes("max.token", buf, KX_TOKEN_MAX + 1000, tok, &err), 0);
  assert_int_equal(strlen(tok), KX_TOKEN_MAX - 1);
  assert_int_equal(tok[KX_TOKEN_MAX - 2], 'x');
  /* One more byte is refused, and so is a long line whose excess is past many blanks. */
  memset(buf, 'x', KX_TOKEN_MAX);
  buf[KX_TOKEN_MAX] = '\n';
  expect_refused("long.token", buf, KX_TOKEN_MAX + 1, KX_E_BAD_REQUEST, "longer than 511");
  memset(buf, 'x', 10);
  memset(buf + 10, ' ', KX_TOKEN_MAX + 100);
  buf[KX_TOKEN_MAX + 110] = 'y';
  expect_refused("gap.token", buf, KX_TOKEN_MAX + 111, KX_E_BAD_REQUEST, "longer than");
  /* A second line, however long, is not read. */
  memset(buf, 'x', sizeof buf);
  memcpy(buf, "short\n", 6);
  assert_int_equal(read_bytes("two.token", buf, sizeof buf, tok, &err), 0);
  assert_string_equal(tok, "short");
}

static void test_refusals(void **state) {
  (void)state;
  expect_refused("empty.token", "", 0, KX_E_BAD_REQUEST, "no token");
  expect_refused("blank.token", " \t\r\n", 4, KX_E_BAD_REQUEST, "no token");
  expect_refused("later.token", "\nsecond\n", 8, KX_E_BAD_REQUEST, "no token");
  expect_refused("nul.token", "ab\0cd\n", 6, KX_E_BAD_REQUEST, "NUL");
  /* a request's token is a UTF-8 JSON string, so this one could never match */
  expect_refused("latin1.token", "caf\xe9\n", 5, KX_E_BAD_REQUEST, "not valid UTF-8 (byte 3)");
  expect_refused("cut.token", "ab\xe2\x82\n", 5, KX_E_BAD_REQUEST, "not valid UTF-8");

  char path[256];
  snprintf(path, sizeof path, "%s/missing.token", kx_test_tmpdir());
  char tok[KX_TOKEN_MAX];
  kx_error err;
  assert_int_equal(kx_token_read_file(path, tok, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, path));
  assert_non_null(strstr(err.message, "No such file"));
  /* A folder opens but cannot be read. */
  assert_int_equal(kx_token_read_file(kx_test_tmpdir(), tok, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, kx_test_tmpdir()));
}

/* Files that never end or never open: refused from fstat, before anything is read. A reader
 * that blocks (a FIFO nobody writes) or loops (/dev/zero) is killed by the alarm, so the test
 * fails instead of hanging. */
static void test_not_regular(void **state) {
  (void)state;
  char fifo[256], tok[KX_TOKEN_MAX];
  kx_error err;
  snprintf(fifo, sizeof fifo, "%s/fifo.token", kx_test_tmpdir());
  assert_int_equal(mkfifo(fifo, 0600), 0);
  const char *paths[] = {fifo, "/dev/zero", "/dev/null"};
  alarm(20);
  for (size_t i = 0; i < sizeof paths / sizeof paths[0]; i++) {
    kx_error_clear(&err);
    int rc = kx_token_read_file(paths[i], tok, &err);
    print_message("token file %s -> %d: %s\n", paths[i], rc, err.message);
    assert_int_equal(rc, -1);
    assert_int_equal(err.code, KX_E_IO_ERROR);
    assert_non_null(strstr(err.message, paths[i]));
    assert_non_null(strstr(err.message, "not a regular file"));
  }
  alarm(0);
  unlink(fifo);
}

/* The first line is read up to a cap (the longest token plus slack for trailing blanks):
 * a longer one is refused as too long even when the rest is blanks, without reading on. */
static void test_oversize(void **state) {
  (void)state;
  size_t n = KX_TOKEN_MAX + (1 << 20);
  char *buf = malloc(n);
  assert_non_null(buf);
  char tok[KX_TOKEN_MAX];
  kx_error err;
  /* a short token followed by a megabyte of blanks, with and without a newline */
  buf[0] = 'a';
  memset(buf + 1, ' ', n - 1);
  int rc = read_bytes("blanks.token", buf, n, tok, &err);
  print_message("'a' + %zu blanks, no newline -> %d: %s\n", n - 1, rc, err.message);
  assert_int_equal(rc, -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  assert_non_null(strstr(err.message, "too long"));
  assert_non_null(strstr(err.message, "blanks.token"));
  buf[n - 1] = '\n';
  rc = read_bytes("blanks-nl.token", buf, n, tok, &err);
  print_message("'a' + %zu blanks + newline -> %d: %s\n", n - 2, rc, err.message);
  assert_int_equal(rc, -1);
  assert_non_null(strstr(err.message, "too long"));
  /* a megabyte of token bytes: too long as well */
  memset(buf, 'x', n);
  rc = read_bytes("huge.token", buf, n, tok, &err);
  print_message("%zu x -> %d: %s\n", n, rc, err.message);
  assert_int_equal(rc, -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  /* the slack still takes a few thousand trailing blanks (editors, Windows, ...) */
  buf[0] = 'a';
  memset(buf + 1, ' ', 2000);
  buf[2001] = '\n';
  assert_int_equal(read_bytes("some-blanks.token", buf, 2002, tok, &err), 0);
  assert_string_equal(tok, "a");
  free(buf);
}

static void test_equal(void **state) {
  (void)state;
  assert_true(kx_token_equal("s3cret", "s3cret"));
  assert_true(kx_token_equal("", ""));
  assert_false(kx_token_equal("s3cret", "s3creT"));
  assert_false(kx_token_equal("s3cret", "s3cre")); /* a prefix is not enough */
  assert_false(kx_token_equal("s3cre", "s3cret"));
  assert_false(kx_token_equal("", "x"));
  assert_false(kx_token_equal("x", ""));

  /* Longest tokens; a difference in the last byte counts. */
  char a[KX_TOKEN_MAX], b[KX_TOKEN_MAX];
  memset(a, 'q', sizeof a - 1);
  a[sizeof a - 1] = '\0';
  memcpy(b, a, sizeof b);
  assert_true(kx_token_equal(a, b));
  b[KX_TOKEN_MAX - 2] = 'r';
  assert_false(kx_token_equal(a, b));

  /* Over-long strings (never produced by the reader) share a long prefix: not equal. */
  char la[KX_TOKEN_MAX + 8], lb[KX_TOKEN_MAX + 8];
  memset(la, 'q', sizeof la - 1);
  la[sizeof la - 1] = '\0';
  memcpy(lb, la, sizeof lb);
  assert_false(kx_token_equal(la, lb));
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_first_line),  cmocka_unit_test(test_length_limit),
      cmocka_unit_test(test_refusals),    cmocka_unit_test(test_oversize),
      cmocka_unit_test(test_not_regular), cmocka_unit_test(test_equal),
  };
  return cmocka_run_group_tests(tests, kx_test_tmpdir_setup, kx_test_tmpdir_teardown);
}
