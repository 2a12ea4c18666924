/* s3_xml.c: the XML the S3 store reads (an element's text, a page of the upload listing) and
 * writes (the multipart upload's completion). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "store/s3_xml.h"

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
      cmocka_unit_test(test_xml),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
