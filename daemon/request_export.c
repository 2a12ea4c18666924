/* An accepted export request → the engine's job: each sample's arrays are views into the
 * payload (the batch dimension dropped), built into a motion when the job asks for it. */
#include <inttypes.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "request.h"
#include "motion/prepare.h"
#include "common/error_text.h"

typedef struct request_ctx {
  const kx_request *req;
  const uint8_t *payload;
} request_ctx;

/* kx_request_motion, its frames made through par when there is one (kx_motion_build_par). */
static int request_motion(const kx_request *req, const uint8_t *payload, int sample,
                          const kx_job_fanout *par, kx_motion *out, kx_error *err) {
  if (req->op != KX_OP_EXPORT || sample < 0 || (uint32_t)sample >= req->B || req->n_arrays < 0 ||
      req->n_arrays > KX_MAX_ARRAYS || (req->n_arrays > 0 && !payload))
    return kx_fail(err, KX_E_INTERNAL, "motion: sample %d of a request with B=%" PRIu32, sample,
                   req->B);
  if (req->J != (uint32_t)kx_skel_joints(req->skeleton))
    return kx_fail(err, KX_E_BAD_SHAPE, "arrays: %" PRIu32 " joints, %s has %d", req->J,
                   kx_skel_name(req->skeleton) ? kx_skel_name(req->skeleton) : "?",
                   kx_skel_joints(req->skeleton));
  if (req->T < 1 || req->T > INT32_MAX)
    return kx_fail(err, KX_E_BAD_SHAPE, "arrays: T must be at least 1");
  /* The parser checked shapes, sizes and layout; the slicing relies on them, so recheck
   * what it uses. */
  const int lead = req->batched ? 1 : 0;
  kx_array_view views[KX_MAX_ARRAYS];
  for (int i = 0; i < req->n_arrays; i++) {
    const kx_array_desc *d = &req->arrays[i];
    if (d->ndim < lead || d->ndim > KX_MAX_DIMS || (lead && d->shape[0] != req->B))
      return kx_fail(err, KX_E_BAD_SHAPE, "%s: leading dimension must be B=%" PRIu32, d->name,
                     req->B);
    const size_t item = kx_dtype_size(d->dtype);
    uint64_t bytes;
    if (kx_shape_bytes(d->ndim, d->shape, item, &bytes) < 0)
      return kx_fail(err, KX_E_BAD_SHAPE, "%s: shape too large", d->name);
    if (item == 0 || bytes != d->nbytes)
      return kx_fail(err, KX_E_BAD_REQUEST, "%s: byte size does not match dtype and shape",
                     d->name);
    /* one sample is 1/B of the bytes */
    const uint64_t per_sample = d->nbytes / req->B;
    views[i] = (kx_array_view){.name = d->name,
                               .dtype = d->dtype,
                               .ndim = d->ndim - lead,
                               .shape = d->shape + lead,
                               .data = payload + d->offset + (uint64_t)sample * per_sample};
  }
  kx_motion_input in = {.skeleton = req->skeleton,
                        .T = (int)req->T,
                        .fps = req->reqopts.fps,
                        .sample = sample,
                        .n_arrays = req->n_arrays,
                        .arrays = views,
                        .bvh_from_globals = 1}; /* the daemon replaces generate.py */
  return par ? kx_motion_build_par(&in, par->run, par->ctx, out, err)
             : kx_motion_build(&in, out, err);
}

int kx_request_motion(const kx_request *req, const uint8_t *payload, int sample, kx_motion *out,
                      kx_error *err) {
  return request_motion(req, payload, sample, NULL, out, err);
}

static int build_sample_on(void *ctx, int sample, const kx_job_fanout *par, kx_motion *out,
                           kx_error *err) {
  const request_ctx *rc = ctx;
  if (request_motion(rc->req, rc->payload, sample, par, out, err) < 0)
    return -1;
  kx_prepare prep = {.resample_fps = rc->req->reqopts.resample_fps,
                     .complete = rc->req->reqopts.complete};
  if (kx_motion_prepare(out, &prep, err) < 0) { /* resample_fps's frames checked */
    kx_motion_free(out);
    return -1;
  }
  return 0;
}

static int build_sample(void *ctx, int sample, kx_motion *out, kx_error *err) {
  return build_sample_on(ctx, sample, NULL, out, err);
}

/* Replies name each file as the store does (s3://BUCKET/KEY for S3). */
static int name_paths(const kx_store *store, kx_job_result *res, kx_error *err) {
  char uri[2 * KX_PATH_MAX];
  for (int i = 0; i < res->n_paths; i++) {
    if (kx_store_uri(store, res->paths[i], uri, sizeof uri) < 0)
      return kx_fail(err, KX_E_INTERNAL, "output: the name of '%s' is too long", res->paths[i]);
    if (strcmp(uri, res->paths[i]) == 0)
      continue;
    char *p = strdup(uri);
    if (p == NULL)
      return kx_fail(err, KX_E_INTERNAL, "out of memory for a path");
    free(res->paths[i]);
    res->paths[i] = p;
  }
  return 0;
}

int kx_request_export(kx_store *store, const kx_request *req, const uint8_t *payload,
                      const kx_job_fanout *fanout, kx_job_result *res, kx_error *err) {
  memset(res, 0, sizeof *res);
  if (req->op != KX_OP_EXPORT)
    return kx_fail(err, KX_E_INTERNAL, "op: not an export request");
  if (req->B > INT_MAX) /* possible only with empty arrays; the job counts in int */
    return kx_fail(err, KX_E_BAD_SHAPE,
                   "arrays: B=%" PRIu32 " samples in %d format(s) is too many files for one "
                   "request (at most %d)",
                   req->B, req->n_formats, INT_MAX);
  request_ctx ctx = {.req = req, .payload = payload};
  kx_job job = {.skeleton = req->skeleton,
                .output = req->output,
                .overwrite = req->reqopts.overwrite,
                .n_formats = req->n_formats,
                .formats = req->formats,
                .options = &req->options,
                .samples = (int)req->B,
                .sample = build_sample,
                .sample_on = build_sample_on,
                .ctx = &ctx,
                .fanout = fanout};
  if (kx_job_run(store, &job, res, err) < 0) {
    if (err->code == KX_E_EXISTS) /* the way out, in the request's own terms */
      kx_error_exists_hint(err, "send overwrite: true", res->n_existing);
    return -1;
  }
  if (name_paths(store, res, err) < 0) {
    kx_job_result_free(res);
    return -1;
  }
  return 0;
}
