/* A request header, parsed and validated into a typed kx_request (request.c): skeleton,
 * formats (their table rows), request options and format options all resolved, so what
 * the header can be refused for is refused before its payload is read. And the adapter
 * that runs an accepted export through the engine's job (request_export.c). */
#ifndef KX_REQUEST_H
#define KX_REQUEST_H

#include <stddef.h>
#include <stdint.h>

#include "motion/arrays.h"
#include "job/job.h"
#include "common/kx_dtype.h"
#include "common/kx_error.h"
#include "job/naming.h"
#include "export/formats.h"
#include "export/options.h"
#include "motion/skeleton.h"
#include "store/store.h"
#include "reqopts.h"
#include "token.h"

typedef enum kx_op { KX_OP_EXPORT, KX_OP_PING, KX_OP_STATS } kx_op;

#define KX_MAX_ARRAYS KX_MOTION_MAX_ARRAYS
#define KX_ID_MAX 256

typedef struct kx_array_desc {
  char name[KX_NAME_MAX];
  kx_dtype dtype;
  int ndim;
  uint64_t shape[KX_MAX_DIMS];
  uint64_t offset; /* into the payload */
  uint64_t nbytes; /* itemsize * prod(shape), checked against the payload */
} kx_array_desc;

typedef struct kx_request {
  kx_op op;
  int op_known;   /* op was read (and is one of the three) */
  int prometheus; /* stats: "prometheus": true asks for the metrics text as well */
  int describe;   /* ping: "describe": true asks for the formats and options as well */
  int has_id;
  char id[KX_ID_MAX];
  int has_token;
  char token[KX_TOKEN_MAX];

  /* export only (valid when op == KX_OP_EXPORT) */
  kx_skel_id skeleton; /* input skeleton, resolved from skeleton/model + joint count */
  /* the request options of the table (reqopts.h): fps (default 30), resample_fps (> 0:
   * each sample resampled to it, resample.h), complete (derive.h), overwrite */
  kx_reqopts reqopts;
  char output[KX_STEM_MAX];
  int formats_given;                             /* 0: the skeleton's defaults */
  int n_formats;                                 /* >= 1 once parsed */
  const kx_format_desc *formats[KX_MAX_FORMATS]; /* their rows, in table order */

  int batched; /* shapes were [B,T,...] */
  uint32_t B;  /* 1 when not batched */
  uint32_t T;
  uint32_t J; /* input joint count */
  int n_arrays;
  kx_array_desc arrays[KX_MAX_ARRAYS];

  /* every format option of the format table that the header gives (compress, csv_header,
   * g1_projection, amass_z_up, betas, ...), validated by the table's rules */
  kx_option_set options;
} kx_request;

/* Parses and validates a JSON header against the payload length.
 * Every failure names the field. On success every array lies inside the payload,
 * no two overlap, shapes/dtypes match the skeleton, and the formats are the rows the
 * skeleton supports (an unknown one, or one the skeleton lacks: unsupported_format). */
int kx_request_parse(const char *json, size_t json_len, uint64_t payload_len, kx_request *req,
                     kx_error *err);
/* Finds a parsed array by name, NULL when absent. */
const kx_array_desc *kx_request_array(const kx_request *req, const char *name);

/* Bytes of the payload the request's arrays use: the end of the last one (the bytes past
 * it are read and dropped). */
uint64_t kx_request_payload_used(const kx_request *req);
/* The export's memory account, an upper bound of what it holds from admission to its
 * reply: the used payload, one sample's normalised motion and the copies made to build it,
 * and the job's paths, store entries and exporter buffers. 0 for ping and stats. */
uint64_t kx_request_footprint(const kx_request *req);

/* Builds sample `sample` of an accepted export request from its payload: the arrays are
 * views into it, the batch dimension dropped (kx_motion_build). */
int kx_request_motion(const kx_request *req, const uint8_t *payload, int sample, kx_motion *out,
                      kx_error *err);

/* Runs an export request that kx_request_parse accepted against `payload` into the store.
 * fanout (NULL: none) writes each sample's formats at once (kx_job). Returns 0 with *res
 * filled (free with kx_job_result_free) or -1 with *err set; on error the store is left as
 * it was. */
int kx_request_export(kx_store *store, const kx_request *req, const uint8_t *payload,
                      const kx_job_fanout *fanout, kx_job_result *res, kx_error *err);

#endif
