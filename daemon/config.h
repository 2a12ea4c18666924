/* The daemon's settings, filled by main.c from the command line and read by everyone else.
 * Defaults live here so --help and the code agree. */
#ifndef KX_CONFIG_H
#define KX_CONFIG_H

#include <stdint.h>

#include "kxp.h"
#include "token.h"

#define KX_DEFAULT_ROOT "./out"
#define KX_DEFAULT_UNIX "./kimodo-exportd.sock"
#define KX_DEFAULT_UNIX_MODE 0660
#define KX_DEFAULT_MAX_HEADER (1u << 20)           /* 1 MiB */
#define KX_DEFAULT_MAX_PAYLOAD (UINT64_C(1) << 30) /* 1 GiB */
#define KX_DEFAULT_MAX_OUTSTANDING 16
#define KX_DEFAULT_MAX_CONNECTIONS 1024
#define KX_DEFAULT_GRACE_S 30.0
/* nothing received and nothing worked on, or replies not read, for this long */
#define KX_DEFAULT_IDLE_TIMEOUT_S 300.0
#define KX_DEFAULT_FRAME_TIMEOUT_S 60.0 /* a started frame must complete within this */
#define KX_DEFAULT_S3_TIMEOUT_S 45.0    /* below the clients' 60 s, with the undo budget */
/* samples x frames x joints of one request (SOMA 77 joints: 16 M is ~13,000 s of 16 samples) */
#define KX_DEFAULT_MAX_ELEMENTS (UINT64_C(1) << 24)
/* the memory accounts (payload + working set) of the exports the daemon holds; reading
 * pauses beyond it. 2 GiB: with the fixed overhead the daemon fits a 4 GB machine */
#define KX_DEFAULT_MAX_INFLIGHT (UINT64_C(2) << 30) /* 2 GiB */
/* Measured on top of --max-inflight (the soak's and test_memory_bounds' peak VmHWM):
 * code, libraries, the pool's threads and malloc arenas. Printed by --help. */
#define KX_FIXED_OVERHEAD_MIB 64
/* Replies queued on one connection beyond this stop reading from it until they drain. */
#define KX_DEFAULT_MAX_REPLY_BYTES (UINT64_C(8) << 20)
/* STATUS= with the counters goes to systemd this often (only under NOTIFY_SOCKET). */
#define KX_DEFAULT_STATUS_INTERVAL_S 5.0
/* GET /metrics: connections at once, and the time each has for a request (headers in,
 * reply out) from its accept or its last reply */
#define KX_DEFAULT_METRICS_MAX_CONNECTIONS 64
#define KX_DEFAULT_METRICS_HEADER_TIMEOUT_S 5.0
#define KX_DEFAULT_LOG_LEVEL 2 /* info, in kx_log_level_names */
/* Per-connection read buffer for everything but payload bytes. */
#define KX_READ_BUFFER 65536

typedef struct kx_config {
  const char *root;                /* a folder, or s3://BUCKET/PREFIX */
  const char *s3_endpoint;         /* NULL: AWS's for s3_region */
  const char *s3_region;           /* NULL: us-east-1 */
  const char *s3_credentials_file; /* NULL: the AWS environment variables */
  int s3_virtual_hosted;           /* BUCKET.host addressing also with s3_endpoint */
  double s3_timeout_s;             /* an export's S3 requests end within this; 0: none */
  const char *unix_path;           /* NULL: no Unix listener */
  const char *tcp;                 /* "HOST:PORT" or NULL */
  int unix_mode;
  int workers;
  uint32_t max_header;
  uint64_t max_payload;
  int max_outstanding;
  int max_connections;
  uint64_t max_reply_bytes;
  double grace_s;
  double idle_timeout_s;  /* 0: none */
  double frame_timeout_s; /* 0: none */
  uint64_t max_elements;
  uint64_t max_inflight;
  int insecure_tcp; /* allow --tcp on a non-loopback address without TLS or a token */
  /* TLS on every TCP listener (tls.h); NULL: plaintext */
  const char *tls_cert;      /* PEM certificate chain, the server's first */
  const char *tls_key;       /* PEM private key */
  const char *tls_client_ca; /* PEM CA certificates client certificates must chain to */
  int fsync;
  /* replaced versions are kept and written over as later temporaries (store/recycle.h) */
  int reuse_replaced;
  int has_token;
  char token[KX_TOKEN_MAX];
  /* systemd deployment (settings.c, activation.c, notify.c) */
  const char *config_path;  /* --config FILE; NULL: no file read */
  const char *token_file;   /* the file token was read from; NULL: no token */
  double status_interval_s; /* STATUS= to systemd every this often; 0: at start and reload */
  /* operations (log.c, metrics.c) */
  int log_level;        /* index in kx_log_level_names: error warn info debug */
  int log_format;       /* 0 text, 1 json */
  const char *metrics;  /* --metrics HOST:PORT, or NULL: no metrics listener */
  int insecure_metrics; /* allow --metrics on a non-loopback address without a token */
  int metrics_max_connections;
  double metrics_header_timeout_s; /* above 0 */
  int n_listen_fds;                /* sockets passed by systemd (fds 3..3+n), used instead of
                              * unix_path and tcp when > 0 */
} kx_config;

#endif
