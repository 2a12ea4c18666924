/* The daemon's settings, filled by main.c from the command line and read by everyone else.
 * Defaults live here so --help and the code agree. */
#ifndef KX_CONFIG_H
#define KX_CONFIG_H

#include <stdint.h>

#include "kxp.h"

#define KX_DEFAULT_ROOT "./out"
#define KX_DEFAULT_UNIX "./kimodo-exportd.sock"
#define KX_DEFAULT_UNIX_MODE 0660
#define KX_DEFAULT_MAX_HEADER (1u << 20)               /* 1 MiB */
#define KX_DEFAULT_MAX_PAYLOAD (UINT64_C(1) << 30)     /* 1 GiB */
#define KX_DEFAULT_MAX_OUTSTANDING 16
#define KX_DEFAULT_MAX_CONNECTIONS 1024
#define KX_DEFAULT_GRACE_S 30.0
/* Replies queued on one connection beyond this stop reading from it until they drain. */
#define KX_DEFAULT_MAX_REPLY_BYTES (UINT64_C(8) << 20)
/* Per-connection read buffer for everything but payload bytes. */
#define KX_READ_BUFFER 65536

typedef struct kx_config {
  const char *root;
  const char *unix_path;   /* NULL: no Unix listener */
  const char *tcp;         /* "HOST:PORT" or NULL */
  int unix_mode;
  int workers;
  uint32_t max_header;
  uint64_t max_payload;
  int max_outstanding;
  int max_connections;
  uint64_t max_reply_bytes;
  double grace_s;
  int fsync;
  int has_token;
  char token[KX_TOKEN_MAX];
} kx_config;

#endif
