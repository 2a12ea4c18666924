/* An export from its description to committed files; see job.h. Everything that can
 * refuse the export (formats, names, existing targets) is checked before the first file is
 * opened, and any later failure aborts the transaction, so a failed export leaves the
 * store as it found it. */
#include "job/job.h"

#include <limits.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "export/bvh.h"
#include "job/naming.h"

/* Every target is checked, so an `exists` names all of them that exist (the first few,
 * then a count) and the way out, rather than only the first. Any other refusal is
 * returned at once. */
#define KX_EXISTS_SHOWN 3
/* On `exists`, *n_exist says how many of the targets are there. */
static int check_targets(kx_store_txn *t, const kx_job_result *res, int *n_existing,
                         kx_error *err) {
  int shown[KX_EXISTS_SHOWN], n_exist = 0;
  for (int i = 0; i < res->n_paths; i++) {
    if (kx_store_check(t, res->paths[i], err) == 0)
      continue;
    if (err->code != KX_E_EXISTS)
      return -1;
    if (n_exist < KX_EXISTS_SHOWN)
      shown[n_exist] = i;
    n_exist++;
  }
  *n_existing = n_exist;
  if (n_exist == 0)
    return 0;
  if (n_exist == 1)
    return kx_fail(err, KX_E_EXISTS, "output: '" KX_PATH_FMT "' already exists",
                   KX_PATH_ARG(res->paths[shown[0]]));
  char list[300];
  size_t len = 0;
  int n_shown = n_exist < KX_EXISTS_SHOWN ? n_exist : KX_EXISTS_SHOWN;
  for (int k = 0; k < n_shown && len < sizeof list; k++) {
    const char *p = res->paths[shown[k]];
    int w = kx_name_show_len(p, 80);
    len += (size_t)snprintf(list + len, sizeof list - len, "%s'%.*s%s'", k ? ", " : "", w, p,
                            strlen(p) > (size_t)w ? "..." : "");
  }
  if (n_exist > n_shown)
    return kx_fail(err, KX_E_EXISTS, "output: %d targets already exist (%s and %d more)", n_exist,
                   list, n_exist - n_shown);
  return kx_fail(err, KX_E_EXISTS, "output: %d targets already exist (%s)", n_exist, list);
}

void kx_job_result_free(kx_job_result *res) {
  if (res == NULL)
    return;
  for (int i = 0; i < res->n_paths; i++) free(res->paths[i]);
  free(res->paths);
  memset(res, 0, sizeof *res);
}

/* Writes one format of one sample into a new file of the transaction: the exporter's bytes,
 * or with parts the n texts given (a BVH made in parts). With lock, the transaction is
 * touched under it only (the fanout's tasks share one). */
static int write_one(kx_store_txn *t, const char *rel, const kx_format_desc *fmt,
                     const kx_motion *m, const kx_option_set *opts, char *const *parts,
                     const size_t *part_len, int n_parts, uint64_t *bytes, pthread_mutex_t *lock,
                     kx_error *err) {
  kx_store_file *f;
  if (lock)
    pthread_mutex_lock(lock);
  int rc = kx_store_open(t, rel, &f, err);
  if (lock)
    pthread_mutex_unlock(lock);
  if (rc < 0)
    return -1;
  kx_sink *sink = kx_store_sink(f);
  if (parts) /* the texts outlive the file: the sink may keep them until its flush */
    for (int p = 0; p < n_parts && rc == 0; p++)
      rc = kx_sink_write_ref(sink, parts[p], part_len[p], err);
  else
    rc = fmt->export_fn(m, opts, sink, err);
  *bytes += sink->bytes; /* before finish, which frees the file and its sink */
  kx_error ferr;
  if (lock)
    pthread_mutex_lock(lock);
  int frc = kx_store_finish(t, f, rc == 0, rc == 0 ? err : &ferr);
  if (lock)
    pthread_mutex_unlock(lock);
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
                   "(at most %d)",
                   job->samples, nf, INT_MAX);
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

/* A BVH of 2·KX_BVH_PART_FRAMES to KX_BVH_SPLIT_MAX_FRAMES frames is made in parts on the
 * fanout's threads (bvh.h), up to KX_BVH_PARTS of them, and the last part done writes the
 * file: one request's BVH, the longest of its files, then takes a fraction of its time.
 * The parts hold the whole text until then, so longer ones are written as one stream. */
#define KX_BVH_PARTS 4
#define KX_BVH_PART_FRAMES 16
#define KX_BVH_SPLIT_MAX_FRAMES 4096
#define KX_FAN_TASKS (KX_MAX_FORMATS + KX_BVH_PARTS)

uint64_t kx_job_working_bytes(const kx_format_desc *const *fmts, int n_fmts, uint64_t samples,
                              uint64_t stem_len, uint64_t T) {
  uint64_t per_frame = 0, parts = 0;
  for (int f = 0; f < n_fmts; f++) { /* a fanout writes every format of a sample at once */
    per_frame += fmts[f]->work_per_frame;
    /* in parts (T may be a resampled motion's frames, so any T): their buffers, the text */
    if (fmts[f]->export_fn == kx_export_bvh)
      parts = KX_EXPORT_WORK_FIXED + (T < KX_BVH_SPLIT_MAX_FRAMES ? T : KX_BVH_SPLIT_MAX_FRAMES) *
                                         KX_BVH_PART_BYTES_PER_FRAME;
  }
  /* a path is the stem, a folder of the same name, a suffix and an index */
  const uint64_t per_path = 2 * stem_len + 48 + sizeof(char *);
  const uint64_t folders = stem_len / 2 + 2; /* each at least one byte and a '/' */
  return samples * (uint64_t)n_fmts * (per_path + KX_STORE_FILE_BYTES) +
         folders * KX_STORE_DIR_BYTES + T * per_frame +
         (uint64_t)(n_fmts > 0 ? n_fmts : 1) * KX_EXPORT_WORK_FIXED + parts;
}


/* One sample's formats written at once: each task opens, exports and finishes its file, or
 * makes one part of the split format's text; the transaction is touched under `lock` only
 * (a transaction belongs to one thread). */
typedef struct fan_files {
  kx_store_txn *t;
  char *const *paths;
  const kx_format_desc *const *fmts;
  const kx_motion *m;
  const kx_option_set *opts;
  pthread_mutex_t lock;
  atomic_int first_failed; /* the format whose file failed first, -1 none; the tasks not
                              yet started then skip their work */
  kx_error first_err;      /* its error, under lock */
  int n_tasks;
  int task_fmt[KX_FAN_TASKS], task_part[KX_FAN_TASKS]; /* part -1: the whole file */
  uint64_t bytes[KX_MAX_FORMATS];
  int split_fmt, n_parts; /* the format made in parts (-1 none) */
  atomic_int parts_left;
  char *part[KX_BVH_PARTS];
  size_t part_len[KX_BVH_PARTS];
} fan_files;

static void fan_fail(fan_files *ff, int f, const kx_error *err) {
  pthread_mutex_lock(&ff->lock);
  int none = -1;
  if (atomic_compare_exchange_strong(&ff->first_failed, &none, f))
    ff->first_err = *err;
  pthread_mutex_unlock(&ff->lock);
}

/* One part of the split format; the last one done writes the file from all of them. */
static void fan_part(fan_files *ff, int p) {
  const int f = ff->split_fmt;
  kx_error err;
  kx_error_clear(&err);
  if (atomic_load(&ff->first_failed) < 0 &&
      kx_bvh_part(ff->m, ff->opts, p, ff->n_parts, &ff->part[p], &ff->part_len[p], &err) < 0)
    fan_fail(ff, f, &err);
  if (atomic_fetch_sub(&ff->parts_left, 1) != 1 || atomic_load(&ff->first_failed) >= 0)
    return;
  if (write_one(ff->t, ff->paths[f], ff->fmts[f], ff->m, ff->opts, ff->part, ff->part_len,
                ff->n_parts, &ff->bytes[f], &ff->lock, &err) < 0)
    fan_fail(ff, f, &err);
}

static void fan_task(void *arg, int i) {
  fan_files *ff = arg;
  const int f = ff->task_fmt[i];
  if (ff->task_part[i] >= 0) {
    fan_part(ff, ff->task_part[i]);
    return;
  }
  if (atomic_load(&ff->first_failed) >= 0)
    return;
  kx_error err;
  kx_error_clear(&err);
  if (write_one(ff->t, ff->paths[f], ff->fmts[f], ff->m, ff->opts, NULL, NULL, 0, &ff->bytes[f],
                &ff->lock, &err) < 0)
    fan_fail(ff, f, &err);
}

/* The tasks: each format's file, the BVH's (when it can be split) as its parts. */
static void fan_plan(fan_files *ff, int nf) {
  ff->split_fmt = -1;
  for (int f = 0; f < nf; f++) {
    int parts = ff->m->T / KX_BVH_PART_FRAMES;
    parts = parts < KX_BVH_PARTS ? parts : KX_BVH_PARTS;
    if (ff->split_fmt < 0 && ff->fmts[f]->export_fn == kx_export_bvh && parts >= 2 &&
        ff->m->T <= KX_BVH_SPLIT_MAX_FRAMES && kx_bvh_parts_ok(ff->opts)) {
      ff->split_fmt = f, ff->n_parts = parts;
      atomic_init(&ff->parts_left, parts);
      for (int p = 0; p < parts; p++, ff->n_tasks++)
        ff->task_fmt[ff->n_tasks] = f, ff->task_part[ff->n_tasks] = p;
    } else {
      ff->task_fmt[ff->n_tasks] = f, ff->task_part[ff->n_tasks++] = -1;
    }
  }
}

/* Every format of one sample through the fanout; on failure *err is the error of the file
 * that failed first (when the disk fills up under two files at once, the one that ran into
 * it first). */
static int write_sample_fanout(const kx_job_fanout *fan, kx_store_txn *t, char *const *paths,
                               const kx_format_desc *const *fmts, int nf, const kx_motion *m,
                               const kx_option_set *opts, uint64_t *bytes, kx_error *err) {
  fan_files *ff = calloc(1, sizeof *ff);
  if (ff == NULL)
    return kx_fail(err, KX_E_INTERNAL, "out of memory for %d files", nf);
  *ff = (fan_files){.t = t, .paths = paths, .fmts = fmts, .m = m, .opts = opts};
  pthread_mutex_init(&ff->lock, NULL);
  atomic_init(&ff->first_failed, -1);
  fan_plan(ff, nf);
  fan->run(fan->ctx, ff->n_tasks, fan_task, ff);
  for (int f = 0; f < nf; f++) *bytes += ff->bytes[f];
  int first = atomic_load(&ff->first_failed);
  if (first >= 0)
    *err = ff->first_err;
  for (int p = 0; p < ff->n_parts; p++) free(ff->part[p]);
  pthread_mutex_destroy(&ff->lock);
  free(ff);
  return first >= 0 ? -1 : 0;
}

/* Whether a sample goes through the fanout: several files, or a BVH it splits. */
static int use_fanout(const kx_job *job, kx_store *store, int nf, const kx_option_set *opts) {
  if (!job->fanout || !kx_store_files_in_parallel(store))
    return 0;
  return nf > 1 || (job->formats[0]->export_fn == kx_export_bvh && kx_bvh_parts_ok(opts));
}

int kx_job_run(kx_store *store, const kx_job *job, kx_job_result *res, kx_error *err) {
  memset(res, 0, sizeof *res);
  kx_option_set defaults;
  const kx_option_set *opts = job->options;
  if (opts == NULL) {
    kx_options_init(&defaults);
    opts = &defaults;
  }
  const kx_format_desc *const *fmts = job->formats;
  const int nf = job->n_formats;
  if (nf < 1 || nf > KX_MAX_FORMATS || fmts == NULL || job->skeleton < 0 ||
      job->skeleton >= KX_SKEL_COUNT)
    return kx_fail(err, KX_E_INTERNAL, "formats: %d for skeleton %d, the job takes 1 to %d", nf,
                   (int)job->skeleton, KX_MAX_FORMATS);
  for (int f = 0; f < nf; f++) /* resolved by the caller; a wrong row is a bug there */
    if (fmts[f] == NULL || fmts[f]->export_fn == NULL ||
        (fmts[f]->skeletons & KX_SKEL_BIT(job->skeleton)) == 0)
      return kx_fail(err, KX_E_INTERNAL, "formats[%d]: not a format %s supports", f,
                     kx_skel_name(job->skeleton));
  if (name_all(job, fmts, nf, res, err) < 0) {
    kx_job_result_free(res);
    return -1;
  }

  int n_existing = 0;
  kx_store_txn *t;
  if (kx_store_begin(store, job->overwrite, &t, err) < 0) {
    kx_job_result_free(res);
    return -1;
  }
  if (check_targets(t, res, &n_existing, err) < 0)
    goto fail;
  for (int s = 0; s < job->samples; s++) {
    kx_motion m;
    if (job->sample(job->ctx, s, &m, err) < 0)
      goto fail;
    if (s == 0)
      res->frames = (uint32_t)m.T;
    if (use_fanout(job, store, nf, opts)) {
      if (write_sample_fanout(job->fanout, t, res->paths + s * nf, fmts, nf, &m, opts, &res->bytes,
                              err) < 0) {
        kx_motion_free(&m);
        goto fail;
      }
    } else {
      for (int f = 0; f < nf; f++)
        if (write_one(t, res->paths[s * nf + f], fmts[f], &m, opts, NULL, NULL, 0, &res->bytes,
                      NULL, err) < 0) {
          kx_motion_free(&m);
          goto fail;
        }
    }
    kx_motion_free(&m);
  }
  if (kx_store_commit(t, err) < 0) { /* commit undid its own work */
    kx_store_txn_free(t);
    kx_job_result_free(res);
    res->n_existing = err->code == KX_E_EXISTS; /* one appeared meanwhile */
    return -1;
  }
  kx_store_txn_free(t);
  res->samples = (uint32_t)job->samples;
  return 0;

fail:
  kx_store_abort(t);
  kx_store_txn_free(t);
  kx_job_result_free(res);
  if (err->code == KX_E_EXISTS)
    res->n_existing = n_existing > 0 ? n_existing : 1;
  return -1;
}
