/* The daemon's output root as a store: a folder (the local store) or s3://BUCKET/PREFIX
 * (the S3 store, with the s3-* settings and credentials from the environment or
 * s3-credentials-file). */
#ifndef KX_ROOT_H
#define KX_ROOT_H

#include "config.h"
#include "store/store.h"

/* Opens the root's store and sweeps what interrupted requests left (a failed sweep is
 * logged, not fatal: it is retried at the next start). */
int kx_root_open(const kx_config *cfg, kx_store **out, kx_error *err);
/* For an S3 root: the settings parse and the credentials load (no network); else 0. */
int kx_root_check_s3(const kx_config *cfg, kx_error *err);
/* SIGHUP: an S3 store reads its credentials again (kept when they do not load). */
void kx_root_reload(const kx_config *cfg, kx_store *store);

#endif
