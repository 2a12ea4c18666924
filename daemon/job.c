/* An export request from parsed header to committed files; see job.h. Everything that
 * can refuse the request (formats, names, existing targets) is checked before the first
 * file is created, and any later failure aborts the stage, so a failed request leaves the
 * root as it found it. */
#include "job.h"

#include <errno.h>
#include <inttypes.h>
#include <limits.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "motion.h"
#include "paths.h"
#include "sink.h"

/* 1 when the request lists `name`. */
static int requested(const kx_request *req, const char *name) {
  for (int i = 0; i < req->n_formats; i++)
    if (strcmp(req->formats[i], name) == 0)
      return 1;
  return 0;
}

int kx_job_formats(const kx_request *req, const kx_format_desc **out, int *n_out,
                   kx_error *err) {
  const char *skel = kx_skel_name(req->skeleton);
  unsigned bit = KX_SKEL_BIT(req->skeleton);
  int n = 0;
  if (req->formats_given) {
    int matched = 0;
    for (int k = 0; k < kx_format_count(); k++) {
      const kx_format_desc *d = kx_format_at(k);
      if (!requested(req, d->name))
        continue;
      matched++;
      if (d->export_fn == NULL || (d->skeletons & bit) == 0)
        return kx_fail(err, KX_E_UNSUPPORTED_FORMAT, "formats: '%s' is not supported for %s",
                       d->name, skel);
      if (n < KX_MAX_FORMATS)
        out[n++] = d;
    }
    /* The names arrive deduplicated, so a shortfall means a name the table lacks. */
    for (int i = 0; matched < req->n_formats && i < req->n_formats; i++)
      if (kx_format_find(req->formats[i]) == NULL)
        return kx_fail(err, KX_E_UNSUPPORTED_FORMAT, "formats: '%s' is not a known format",
                       req->formats[i]);
  } else {
    for (int k = 0; k < kx_format_count() && n < KX_MAX_FORMATS; k++) {
      const kx_format_desc *d = kx_format_at(k);
      if (d->export_fn != NULL && (d->defaults & bit) != 0)
        out[n++] = d;
    }
  }
  if (n == 0)
    return kx_fail(err, KX_E_UNSUPPORTED_FORMAT, "formats: no format can be written for %s",
                   skel);
  *n_out = n;
  return 0;
}

void kx_job_result_free(kx_job_result *res) {
  if (res == NULL)
    return;
  for (int i = 0; i < res->n_paths; i++)
    free(res->paths[i]);
  free(res->paths);
  memset(res, 0, sizeof *res);
}

/* Writes one format of one sample into its staged temporary. */
static int write_one(kx_stage *st, const char *rel, const kx_format_desc *fmt,
                     const kx_motion *m, uint64_t *bytes, kx_error *err) {
  int fd = kx_stage_open(st, rel, err);
  if (fd < 0)
    return -1;
  /* The sink names the file in its io_error messages: a long path is shortened there so the
   * message keeps the reason (the errno text) after it. */
  char shown[KX_SHOWN_MAX];
  kx_paths_shown(rel, shown, sizeof shown);
  kx_file_sink fs;
  if (kx_file_sink_init(&fs, fd, shown, err) < 0) {
    close(fd);
    return -1;
  }
  int rc = fmt->export_fn(m, &fs.base, err);
  if (rc == 0)
    rc = kx_file_sink_flush(&fs, err);
  *bytes += fs.base.bytes;
  kx_file_sink_release(&fs);
  /* close can report a deferred write error (NFS, quota): the file is not complete. */
  if (close(fd) < 0 && rc == 0)
    rc = kx_fail(err, KX_E_IO_ERROR, "write %s: close failed: %s", shown, strerror(errno));
  return rc;
}

int kx_job_export(const kx_job_config *cfg, const kx_request *req, const uint8_t *payload,
                  kx_job_result *res, kx_error *err) {
  memset(res, 0, sizeof *res);
  if (req->op != KX_OP_EXPORT)
    return kx_fail(err, KX_E_INTERNAL, "op: not an export request");

  const kx_format_desc *fmts[KX_MAX_FORMATS];
  int nf = 0;
  if (kx_job_formats(req, fmts, &nf, err) < 0)
    return -1;

  char clean[KX_STEM_MAX], base[KX_STEM_MAX];
  if (kx_paths_clean_stem(req->output, clean, sizeof clean, base, sizeof base, err) < 0)
    return -1;

  /* Paths are counted in int; the payload limit keeps real batches far below this. */
  if (req->B < 1 || req->B > (uint32_t)(INT_MAX / nf))
    return kx_fail(err, KX_E_BAD_SHAPE,
                   "arrays: B=%" PRIu32 " samples in %d format(s) is too many files for one "
                   "request (at most %d)", req->B, nf, INT_MAX);
  int B = (int)req->B;
  int n = B * nf;
  res->paths = calloc((size_t)n, sizeof *res->paths);
  if (res->paths == NULL)
    return kx_fail(err, KX_E_INTERNAL, "out of memory for %d paths", n);
  char path[KX_PATH_MAX];
  for (int s = 0; s < B; s++)
    for (int f = 0; f < nf; f++) {
      if (kx_paths_output(clean, base, B, s, fmts[f], path, sizeof path, err) < 0)
        goto fail_paths;
      res->paths[res->n_paths] = strdup(path);
      if (res->paths[res->n_paths] == NULL) {
        kx_fail(err, KX_E_INTERNAL, "out of memory for a path");
        goto fail_paths;
      }
      res->n_paths++;
    }
  if (kx_paths_check_unique((const char *const *)res->paths, n, err) < 0)
    goto fail_paths;

  kx_stage st;
  kx_stage_init(&st, cfg->root_fd, req->overwrite, cfg->fsync);
  for (int i = 0; i < n; i++)
    if (kx_stage_check(&st, res->paths[i], err) < 0)
      goto fail_stage;

  for (int s = 0; s < B; s++) {
    kx_motion m;
    if (kx_motion_from_request(req, payload, s, &m, err) < 0)
      goto fail_stage;
    for (int f = 0; f < nf; f++) {
      if (write_one(&st, res->paths[s * nf + f], fmts[f], &m, &res->bytes, err) < 0) {
        kx_motion_free(&m);
        goto fail_stage;
      }
    }
    kx_motion_free(&m);
  }
  if (kx_stage_commit(&st, err) < 0)
    goto fail_commit; /* commit undid its renames and removed the rest itself */
  kx_stage_free(&st);
  res->samples = req->B;
  res->frames = req->T;
  return 0;

fail_stage:
  kx_stage_abort(&st);
fail_commit:
  kx_stage_free(&st);
fail_paths:
  kx_job_result_free(res);
  return -1;
}
