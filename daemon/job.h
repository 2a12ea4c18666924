/* One export request's life on a worker thread: resolve formats, name and check every
 * output, validate and normalise each sample, write each format to a staged temporary,
 * commit all or nothing. No sockets, no event loop: the daemon's pool, the tests and an
 * offline convert mode call it alike. */
#ifndef KX_JOB_H
#define KX_JOB_H

#include <stdint.h>

#include "formats.h"
#include "kxp.h"

typedef struct kx_job_config {
  int root_fd; /* the output root, from kx_paths_open_root */
  int fsync;   /* fsync files and folders before and after the renames */
} kx_job_config;

typedef struct kx_job_result {
  int n_paths;
  char **paths;     /* relative to the root, in the order written; malloc'd */
  uint32_t samples; /* B */
  uint32_t frames;  /* T */
  uint64_t bytes;   /* bytes written over all files */
} kx_job_result;

/* Formats a request asks for (or the defaults for its skeleton), always in table order
 * (npz, bvh, csv, amass) whatever order the request lists them in. unsupported_format names
 * the format and the skeleton. */
int kx_job_formats(const kx_request *req, const kx_format_desc **out, int *n_out,
                   kx_error *err);

/* Runs an export request whose header kx_request_parse accepted against `payload`.
 * Returns 0 with *res filled (free with kx_job_result_free) or -1 with *err set; on error
 * the root is left as it was (nothing created, no temporaries). */
int kx_job_export(const kx_job_config *cfg, const kx_request *req, const uint8_t *payload,
                  kx_job_result *res, kx_error *err);
void kx_job_result_free(kx_job_result *res);

#endif
