/* Reading an S3-compatible bucket, for inputs (convert s3://BUCKET/PREFIX): the objects
 * under a prefix, listed page by page (ListObjectsV2 with continuation tokens, s3_list.c),
 * and an object read into memory within a byte bound (GET, s3_get.c). A reader is shared by
 * threads: each request takes a pooled handle that keeps its connection. */
#ifndef KX_S3_READ_H
#define KX_S3_READ_H

#include <stddef.h>
#include <stdint.h>

#include "common/kx_error.h"
#include "store/s3_config.h"
#include "store/s3_http.h"

typedef struct kx_s3_reader kx_s3_reader;

/* A reader of cfg's bucket (cfg->prefix is not used by the reader itself); unauthorized
 * when cfg has no credentials. Nothing is sent until the first request. */
int kx_s3_reader_open(const kx_s3_config *cfg, kx_s3_reader **out, kx_error *err);
void kx_s3_reader_close(kx_s3_reader *r);
const kx_s3_config *kx_s3_reader_config(const kx_s3_reader *r);

/* One request on a pooled handle: 0 for a 2xx answer, else -1 with *err (kx_s3_status).
 * Free resp with kx_s3_response_free (also after a failure). */
int kx_s3_reader_call(kx_s3_reader *r, const kx_s3_request *req, kx_s3_response *resp,
                      kx_error *err);

/* The object at key, whole, in a malloc'd NUL-terminated buffer of *len bytes (+1), when it
 * has at most max bytes: more is too_large, found out as the bytes arrive (the answer's
 * Content-Length or its body), never held beyond max + one network read. A missing key is
 * io_error naming s3://BUCKET/KEY and 404. */
int kx_s3_get(kx_s3_reader *r, const char *key, uint64_t max, uint8_t **buf, size_t *len,
              kx_error *err);

/* ---- listing ------------------------------------------------------------------- */

typedef struct kx_s3_object {
  char *key;
  uint64_t size;
} kx_s3_object;

typedef struct kx_s3_list_page {
  int n;
  kx_s3_object *objects;
  int truncated;
  char *next_token; /* NextContinuationToken ("" when none) */
} kx_s3_list_page;

/* Parses a ListBucketResult (ListObjectsV2): 0, or -1 when it is not one, an object has no
 * key or a size that is not a number, or out of memory. */
int kx_s3_xml_list_page(const char *body, size_t len, kx_s3_list_page *out);
void kx_s3_list_page_free(kx_s3_list_page *p);

/* Calls fn for every object whose key starts with prefix, in the server's order (keys in
 * UTF-8 binary order), asking for page_keys keys a page (0: the server's default, 1000) and
 * following the continuation tokens to the end. Stops at fn's first -1. */
typedef int (*kx_s3_list_fn)(void *ctx, const char *key, uint64_t size, kx_error *err);
int kx_s3_list(kx_s3_reader *r, const char *prefix, int page_keys, kx_s3_list_fn fn, void *ctx,
               kx_error *err);

#endif
