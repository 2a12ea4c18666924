/* s3_list.c: a ListObjectsV2 page (ListBucketResult) parsed with and without the S3
 * namespace: its objects' keys (XML escapes undone) and sizes, IsTruncated and the
 * continuation token; documents that are not a page, or whose objects lack a key or have
 * a size that is not a number, are refused. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "store/s3_read.h"

static int parse(const char *xml, kx_s3_list_page *pg) {
  return kx_s3_xml_list_page(xml, strlen(xml), pg);
}

static void test_page(void **state) {
  (void)state;
  const char *xml =
      "<?xml version=\"1.0\" encoding=\"UTF-8\"?>"
      "<ListBucketResult xmlns=\"http://s3.amazonaws.com/doc/2006-03-01/\"><Name>b</Name>"
      "<Prefix>in/</Prefix><KeyCount>3</KeyCount><MaxKeys>3</MaxKeys>"
      "<IsTruncated>true</IsTruncated><NextContinuationToken>1ueGcxLPRx1Tr/XYExHnhbYLgveDs2J/"
      "wm36Hy4vbOwM=</NextContinuationToken>"
      "<Contents><Key>in/a.npz</Key><LastModified>2026-01-01T00:00:00.000Z</LastModified>"
      "<ETag>&quot;x&quot;</ETag><Size>1234</Size><StorageClass>STANDARD</StorageClass>"
      "</Contents>"
      "<Contents><Key>in/b &amp; c.bvh</Key><Size>0</Size></Contents>"
      "<Contents><Key>in/big.csv</Key><Size>5368709120</Size></Contents>"
      "</ListBucketResult>";
  kx_s3_list_page pg;
  assert_int_equal(parse(xml, &pg), 0);
  assert_int_equal(pg.n, 3);
  assert_string_equal(pg.objects[0].key, "in/a.npz");
  assert_int_equal(pg.objects[0].size, 1234);
  assert_string_equal(pg.objects[1].key, "in/b & c.bvh");
  assert_int_equal(pg.objects[1].size, 0);
  assert_true(pg.objects[2].size == UINT64_C(5368709120)); /* over 32 bits */
  assert_int_equal(pg.truncated, 1);
  assert_string_equal(pg.next_token, "1ueGcxLPRx1Tr/XYExHnhbYLgveDs2J/wm36Hy4vbOwM=");
  kx_s3_list_page_free(&pg);
  assert_int_equal(pg.n, 0);
}

static void test_last_and_empty_pages(void **state) {
  (void)state;
  kx_s3_list_page pg;
  assert_int_equal(parse("<ListBucketResult><IsTruncated>false</IsTruncated><Contents><Key>k"
                         "</Key><Size>7</Size></Contents></ListBucketResult>",
                         &pg),
                   0);
  assert_int_equal(pg.n, 1);
  assert_int_equal(pg.truncated, 0);
  assert_string_equal(pg.next_token, "");
  kx_s3_list_page_free(&pg);
  assert_int_equal(parse("<ListBucketResult><KeyCount>0</KeyCount></ListBucketResult>", &pg), 0);
  assert_int_equal(pg.n, 0);
  assert_int_equal(pg.truncated, 0);
  kx_s3_list_page_free(&pg);
}

static void test_refused(void **state) {
  (void)state;
  const char *bad[] = {
      "",
      "not xml",
      "<ListMultipartUploadsResult></ListMultipartUploadsResult>",
      "<Error><Code>AccessDenied</Code></Error>",
      "<ListBucketResult><Contents><Size>1</Size></Contents></ListBucketResult>",
      "<ListBucketResult><Contents><Key></Key><Size>1</Size></Contents></ListBucketResult>",
      "<ListBucketResult><Contents><Key>k</Key></Contents></ListBucketResult>",
      "<ListBucketResult><Contents><Key>k</Key><Size>-1</Size></Contents></ListBucketResult>",
      "<ListBucketResult><Contents><Key>k</Key><Size>1e3</Size></Contents></ListBucketResult>",
      ("<ListBucketResult><Contents><Key>k</Key><Size>99999999999999999999999</Size>"
       "</Contents></ListBucketResult>"), /* one string, over two lines */
      "<ListBucketResult><Contents><Key>k</Key><Size>1</Size></Contents>",
  };
  for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
    kx_s3_list_page pg;
    if (kx_s3_xml_list_page(bad[i], strlen(bad[i]), &pg) != -1)
      fail_msg("taken as a page: %s", bad[i]);
    assert_int_equal(pg.n, 0);
    assert_null(pg.objects);
  }
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_page),
      cmocka_unit_test(test_last_and_empty_pages),
      cmocka_unit_test(test_refused),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
