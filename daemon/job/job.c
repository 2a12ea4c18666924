/* An export from its description to committed files; see job.h. Everything that can
 * refuse the export (formats, names, existing targets) is checked before the first file is
 * opened, and any later failure aborts the transaction, so a failed export leaves the
 * store as it found it. */
#include "job.h"

#include <limits.h>
#include <stdlib.h>
#include <string.h>

#include "naming.h"

void kx_job_result_free(kx_job_result *res) {
  if (res == NULL)
    return;
  for (int i = 0; i < res->n_paths; i++)
    free(res->paths[i]);
  free(res->paths);
  memset(res, 0, sizeof *res);
}

/* Writes one format of one sample into a new file of the transaction. */
static int write_one(kx_store_txn *t, const char *rel, const kx_format_desc *fmt,
                     const kx_motion *m, const kx_option_set *opts, uint64_t *bytes,
                     kx_error *err) {
  kx_store_file *f;
  if (kx_store_open(t, rel, &f, err) < 0)
    return -1;
  kx_sink *sink = kx_store_sink(f);
  int rc = fmt->export_fn(m, opts, sink, err);
  *bytes += sink->bytes; /* before finish, which frees the file and its sink */
  kx_error ferr;
  int frc = kx_store_finish(t, f, rc == 0, rc == 0 ? err : &ferr);
  return rc == 0 ? frc : -1;
}

/* Every output path, sample by sample, formats in table order. */
static int name_all(const kx_job *job, const kx_format_desc *const *fmts, int nf,
                    kx_job_result *res, kx_error *err) {
  char clean[KX_PATH_MAX], base[KX_PATH_MAX];
  if (kx_name_clean_stem(job->output, clean, sizeof clean, base, sizeof base, err) < 0)
    return -1;
  /* Paths are counted in int; the payload limit keeps real batches far below this. */
  if (job->samples < 1 || job->samples > INT_MAX / nf)
    return kx_fail(err, KX_E_BAD_SHAPE,
                   "arrays: B=%d samples in %d format(s) is too many files for one request "
                   "(at most %d)", job->samples, nf, INT_MAX);
  int n = job->samples * nf;
  res->paths = calloc((size_t)n, sizeof *res->paths);
  if (res->paths == NULL)
    return kx_fail(err, KX_E_INTERNAL, "out of memory for %d paths", n);
  char path[KX_PATH_MAX];
  for (int s = 0; s < job->samples; s++)
    for (int f = 0; f < nf; f++) {
      if (kx_name_output(clean, base, job->samples, s, fmts[f], path, sizeof path, err) < 0)
        return -1;
      if ((res->paths[res->n_paths] = strdup(path)) == NULL)
        return kx_fail(err, KX_E_INTERNAL, "out of memory for a path");
      res->n_paths++;
    }
  return kx_name_check_unique((const char *const *)res->paths, n, err);
}

int kx_job_run(kx_store *store, const kx_job *job, kx_job_result *res, kx_error *err) {
  memset(res, 0, sizeof *res);
  kx_option_set defaults;
  const kx_option_set *opts = job->options;
  if (opts == NULL) {
    kx_options_init(&defaults);
    opts = &defaults;
  }
  const kx_format_desc *fmts[KX_MAX_FORMATS];
  int nf = 0;
  if (kx_formats_resolve(job->skeleton, job->formats_given, job->formats, job->n_formats, fmts,
                         &nf, err) < 0)
    return -1;
  if (name_all(job, fmts, nf, res, err) < 0) {
    kx_job_result_free(res);
    return -1;
  }

  kx_store_txn *t;
  if (kx_store_begin(store, job->overwrite, &t, err) < 0) {
    kx_job_result_free(res);
    return -1;
  }
  for (int i = 0; i < res->n_paths; i++)
    if (kx_store_check(t, res->paths[i], err) < 0)
      goto fail;
  for (int s = 0; s < job->samples; s++) {
    kx_motion m;
    if (job->sample(job->ctx, s, &m, err) < 0)
      goto fail;
    if (s == 0)
      res->frames = (uint32_t)m.T;
    for (int f = 0; f < nf; f++)
      if (write_one(t, res->paths[s * nf + f], fmts[f], &m, opts, &res->bytes, err) < 0) {
        kx_motion_free(&m);
        goto fail;
      }
    kx_motion_free(&m);
  }
  if (kx_store_commit(t, err) < 0) { /* commit undid its own work */
    kx_store_txn_free(t);
    kx_job_result_free(res);
    return -1;
  }
  kx_store_txn_free(t);
  res->samples = (uint32_t)job->samples;
  return 0;

fail:
  kx_store_abort(t);
  kx_store_txn_free(t);
  kx_job_result_free(res);
  return -1;
}
