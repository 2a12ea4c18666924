/* The S3 store's offline parts: s3:// roots and endpoints, AWS credentials files and
 * environment variables, SigV4's canonical query strings and URI encoding, payload hashes,
 * and the XML the store reads and writes. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "store/s3_config.h"
#include "store/s3_sign.h"
#include "store/s3_xml.h"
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

static void test_canonical_query(void **state) {
  (void)state;
  char q[256];
  kx_s3_param up[] = {{"uploads", NULL}};
  assert_int_equal(kx_s3_query(up, 1, q, sizeof q), 8);
  assert_string_equal(q, "uploads=");
  kx_s3_param part[] = {{"uploadId", "2~a/b+c="}, {"partNumber", "3"}};
  assert_true(kx_s3_query(part, 2, q, sizeof q) > 0);
  assert_string_equal(q, "partNumber=3&uploadId=2~a%2Fb%2Bc%3D");
  kx_s3_param list[] = {{"uploads", ""}, {"prefix", "runs/a b/"}, {"key-marker", "k"}};
  assert_true(kx_s3_query(list, 3, q, sizeof q) > 0);
  assert_string_equal(q, "key-marker=k&prefix=runs%2Fa%20b%2F&uploads=");
  assert_int_equal(kx_s3_query(list, 3, q, 10), -1);
  char e[64];
  assert_true(kx_s3_uri_encode("dir/a b_~.npz", 1, e, sizeof e) > 0);
  assert_string_equal(e, "dir/a%20b_~.npz");
  assert_true(kx_s3_uri_encode("\xc3\xa9", 1, e, sizeof e) > 0);
  assert_string_equal(e, "%C3%A9");
}

static void test_sha256(void **state) {
  (void)state;
  char hex[65];
  kx_s3_sha256_hex("", 0, hex);
  assert_string_equal(hex, "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  kx_s3_sha256_hex("abc", 3, hex);
  assert_string_equal(hex, "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

static void test_xml(void **state) {
  (void)state;
  const char *init = "<?xml version=\"1.0\"?><InitiateMultipartUploadResult xmlns=\"http://s3."
                     "amazonaws.com/doc/2006-03-01/\"><Bucket>b</Bucket><Key>k</Key><UploadId>"
                     "2~xyz</UploadId></InitiateMultipartUploadResult>";
  char id[64];
  assert_int_equal(kx_s3_xml_text(init, strlen(init), "UploadId", id, sizeof id), 1);
  assert_string_equal(id, "2~xyz");
  assert_int_equal(kx_s3_xml_text(init, strlen(init), "Code", id, sizeof id), 0);
  assert_int_equal(kx_s3_xml_text("not xml", 7, "Code", id, sizeof id), -1);
  const char *list = "<ListMultipartUploadsResult><IsTruncated>true</IsTruncated>"
                     "<NextKeyMarker>p/b</NextKeyMarker><NextUploadIdMarker>2~b"
                     "</NextUploadIdMarker><Upload><Key>p/a</Key><UploadId>2~a</UploadId>"
                     "</Upload><Upload><Key>p/b</Key><UploadId>2~b</UploadId></Upload>"
                     "</ListMultipartUploadsResult>";
  kx_s3_upload_page pg;
  assert_int_equal(kx_s3_xml_upload_page(list, strlen(list), &pg), 0);
  assert_int_equal(pg.n, 2);
  assert_string_equal(pg.uploads[1].key, "p/b");
  assert_string_equal(pg.uploads[1].upload_id, "2~b");
  assert_int_equal(pg.truncated, 1);
  assert_string_equal(pg.next_key, "p/b");
  kx_s3_upload_page_free(&pg);
  assert_int_equal(kx_s3_xml_upload_page(init, strlen(init), &pg), -1);
  const char etags[2][KX_S3_ETAG_MAX] = {"\"aa\"", "\"b<b\""};
  size_t len;
  char *body = kx_s3_xml_complete(etags, 2, &len);
  assert_non_null(body);
  assert_int_equal(strlen(body), len);
  assert_non_null(strstr(body, "<Part><PartNumber>1</PartNumber><ETag>\"aa\"</ETag></Part>"));
  assert_non_null(strstr(body, "<PartNumber>2</PartNumber><ETag>\"b&lt;b\"</ETag>"));
  free(body);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_root_and_endpoint),
      cmocka_unit_test(test_credentials_file),
      cmocka_unit_test(test_credentials_env),
      cmocka_unit_test(test_canonical_query),
      cmocka_unit_test(test_sha256),
      cmocka_unit_test(test_xml),
  };
  return cmocka_run_group_tests(tests, kx_test_tmpdir_setup, kx_test_tmpdir_teardown);
}
