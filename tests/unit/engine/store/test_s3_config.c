/* s3_config.c, the S3 store's settings: s3:// roots and endpoints, AWS credentials files
 * and environment variables. (SigV4's parts: test_s3_sign.c; the XML: test_s3_xml.c.) */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmocka.h>

#include "store/s3_config.h"
#include "testutil.h"

static void test_root_and_endpoint(void **state) {
  (void)state;
  kx_s3_config c;
  kx_error err;
  assert_int_equal(kx_s3_config_init(&c, "s3://my-bucket/runs/a", NULL, "eu-west-1", &err), 0);
  assert_string_equal(c.bucket, "my-bucket");
  assert_string_equal(c.prefix, "runs/a/");
  assert_string_equal(c.endpoint, "https://s3.eu-west-1.amazonaws.com");
  assert_int_equal(c.path_style, 0);
  assert_int_equal(c.verify_tls, 1);
  assert_int_equal(kx_s3_config_init(&c, "s3://bkt", "http://127.0.0.1:8000/", NULL, &err), 0);
  assert_string_equal(c.prefix, "");
  assert_string_equal(c.endpoint, "http://127.0.0.1:8000");
  assert_string_equal(c.region, "us-east-1");
  assert_int_equal(c.path_style, 1);
  const char *bad[] = {"s3://ab/x", "s3://Big/x",    "s3://-ab/x",
                       "/data",     "s3://abc/x//y", "s3://abc/../x"};
  for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
    assert_int_equal(kx_s3_config_init(&c, bad[i], NULL, NULL, &err), -1);
    assert_int_equal(err.code, KX_E_BAD_REQUEST);
    assert_non_null(strstr(err.message, "root"));
  }
  assert_int_equal(kx_s3_config_init(&c, "s3://abc", "ftp://h", NULL, &err), -1);
  assert_non_null(strstr(err.message, "s3-endpoint"));
  assert_int_equal(kx_s3_config_init(&c, "s3://abc", "http://h/path", NULL, &err), -1);
  assert_int_equal(kx_s3_config_init(&c, "s3://abc", NULL, "EU West", &err), -1);
  assert_non_null(strstr(err.message, "s3-region"));
}

static void write_file(const char *path, const char *text) {
  FILE *f = fopen(path, "w");
  assert_non_null(f);
  fputs(text, f);
  fclose(f);
}

static void test_credentials_file(void **state) {
  (void)state;
  char path[128];
  snprintf(path, sizeof path, "%s/credentials", kx_test_tmpdir());
  write_file(path, "# comment\n[default]\naws_access_key_id = AKID\n"
                   "aws_secret_access_key=SECRET/with+chars\n\n[profile other]\n"
                   "aws_access_key_id=OTHER\naws_secret_access_key = OS\n"
                   "aws_session_token = TOK\n");
  kx_s3_credentials c;
  kx_error err;
  assert_int_equal(kx_s3_credentials_read(path, "default", &c, &err), 0);
  assert_string_equal(c.access_key, "AKID");
  assert_string_equal(c.secret_key, "SECRET/with+chars");
  assert_string_equal(c.session_token, "");
  assert_int_equal(kx_s3_credentials_read(path, "other", &c, &err), 0);
  assert_string_equal(c.access_key, "OTHER");
  assert_string_equal(c.session_token, "TOK");
  assert_int_equal(kx_s3_credentials_read(path, "nope", &c, &err), -1);
  assert_non_null(strstr(err.message, "[nope]"));
  setenv("AWS_PROFILE", "other", 1);
  assert_int_equal(kx_s3_credentials_load(path, &c, &err), 0);
  assert_string_equal(c.access_key, "OTHER");
  unsetenv("AWS_PROFILE");
  write_file(path, "[default]\naws_access_key_id = ONLY\n");
  assert_int_equal(kx_s3_credentials_read(path, "default", &c, &err), -1);
  assert_non_null(strstr(err.message, "aws_secret_access_key"));
  write_file(path, "[default\n");
  assert_int_equal(kx_s3_credentials_read(path, "default", &c, &err), -1);
  assert_non_null(strstr(err.message, "line 1"));
  assert_int_equal(kx_s3_credentials_read("/nonexistent/creds", "default", &c, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "/nonexistent/creds"));
  /* an operator's file: a FIFO nobody writes is refused at once, not waited on */
  char fifo[160];
  snprintf(fifo, sizeof fifo, "%s/credentials.fifo", kx_test_tmpdir());
  unlink(fifo);
  assert_int_equal(mkfifo(fifo, 0600), 0);
  assert_int_equal(kx_s3_credentials_read(fifo, "default", &c, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "s3-credentials-file"));
  unlink(fifo);
}

static void test_credentials_env(void **state) {
  (void)state;
  setenv("AWS_ACCESS_KEY_ID", "ENVID", 1);
  setenv("AWS_SECRET_ACCESS_KEY", "ENVSECRET", 1);
  kx_s3_credentials c;
  kx_error err;
  assert_int_equal(kx_s3_credentials_load(NULL, &c, &err), 0);
  assert_string_equal(c.access_key, "ENVID");
  assert_string_equal(c.secret_key, "ENVSECRET");
  unsetenv("AWS_ACCESS_KEY_ID");
  unsetenv("AWS_SECRET_ACCESS_KEY");
  setenv("AWS_SHARED_CREDENTIALS_FILE", "/nonexistent/shared", 1);
  assert_int_equal(kx_s3_credentials_load(NULL, &c, &err), -1);
  assert_non_null(strstr(err.message, "/nonexistent/shared"));
  unsetenv("AWS_SHARED_CREDENTIALS_FILE");
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_root_and_endpoint),
      cmocka_unit_test(test_credentials_file),
      cmocka_unit_test(test_credentials_env),
  };
  return cmocka_run_group_tests(tests, kx_test_tmpdir_setup, kx_test_tmpdir_teardown);
}
