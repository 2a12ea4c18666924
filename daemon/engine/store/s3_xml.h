/* The few S3 XML documents the store reads and writes, through libxml2: an element's text
 * (UploadId, an error's Code and Message), a ListMultipartUploads page, and the
 * CompleteMultipartUpload body. */
#ifndef KX_S3_XML_H
#define KX_S3_XML_H

#include <stddef.h>

#define KX_S3_ETAG_MAX 128
#define KX_S3_UPLOAD_ID_MAX 512

/* The text of the first element named `name` (any namespace) in the document: 1 found,
 * 0 not there, -1 not XML. */
int kx_s3_xml_text(const char *body, size_t len, const char *name, char *out, size_t cap);

typedef struct kx_s3_upload {
  char *key;
  char *upload_id;
} kx_s3_upload;

typedef struct kx_s3_upload_page {
  int n;
  kx_s3_upload *uploads;
  int truncated;
  char *next_key, *next_upload_id; /* the markers for the next page ("" when none) */
} kx_s3_upload_page;

/* Parses a ListMultipartUploadsResult; 0, or -1 when it is not one (or out of memory). */
int kx_s3_xml_upload_page(const char *body, size_t len, kx_s3_upload_page *out);
void kx_s3_upload_page_free(kx_s3_upload_page *p);

/* A CompleteMultipartUpload body for parts 1..n with these ETags; malloc'd, NULL when out of
 * memory. */
char *kx_s3_xml_complete(const char (*etags)[KX_S3_ETAG_MAX], int n, size_t *len);

#endif
