/* Where an S3 store writes and as whom: the s3://BUCKET/PREFIX root, the endpoint and
 * region, the addressing style, and credentials from the AWS environment variables or an
 * AWS credentials file ([profile] sections). */
#ifndef KX_S3_CONFIG_H
#define KX_S3_CONFIG_H

#include <stddef.h>

#include "common/kx_error.h"

#define KX_S3_KEY_MAX 1024

typedef struct kx_s3_credentials {
  char access_key[128];
  char secret_key[128];
  char session_token[2048]; /* "" when none */
} kx_s3_credentials;

typedef struct kx_s3_config {
  char bucket[64];
  char prefix[KX_S3_KEY_MAX]; /* "" or ends with '/'; never starts with '/' */
  char endpoint[512];         /* scheme://host[:port], no path, no trailing '/' */
  char region[64];
  int path_style; /* 1: scheme://host/BUCKET/KEY; 0: scheme://BUCKET.host/KEY */
  int verify_tls; /* 1 unless a test turns it off */
  long connect_timeout_ms;
  long stall_timeout_s; /* a transfer slower than 1 byte/s for this long fails */
  int retries;          /* attempts after the first, on 5xx, throttling or a lost connection */
  /* a transaction's requests, retries included, end within this from its begin, and its
   * undoing (aborts, a rollback's deletes) within kx_s3_undo_ms more */
  long timeout_ms;
  kx_s3_credentials cred;
} kx_s3_config;

/* Below a client's default 60 s wait for a reply, with the undo budget and some work. */
#define KX_S3_DEFAULT_TIMEOUT_MS 45000L
/* What undoing a failed transaction may take after its timeout: a quarter, at most 5 s. */
long kx_s3_undo_ms(const kx_s3_config *cfg);

/* 1 when root names an S3 store (starts with "s3://"). */
int kx_s3_is_uri(const char *root);

/* Fills *cfg from the root URI, the endpoint (NULL or "": AWS's for the region) and the
 * region (NULL or "": us-east-1), with default timeouts, retries and addressing (path-style
 * for a given endpoint, virtual-hosted for AWS). Credentials are left empty. */
int kx_s3_config_init(kx_s3_config *cfg, const char *root, const char *endpoint, const char *region,
                      kx_error *err);

/* Credentials from `file` (the AWS format; profile from $AWS_PROFILE, else "default") when
 * file is given, else from $AWS_ACCESS_KEY_ID / $AWS_SECRET_ACCESS_KEY / $AWS_SESSION_TOKEN,
 * else from $AWS_SHARED_CREDENTIALS_FILE or ~/.aws/credentials. */
int kx_s3_credentials_load(const char *file, kx_s3_credentials *out, kx_error *err);

/* One profile of an AWS credentials file. */
int kx_s3_credentials_read(const char *file, const char *profile, kx_s3_credentials *out,
                           kx_error *err);

#endif
