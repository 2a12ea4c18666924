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

#include "common/kx_spin.h"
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

/* Exports one format of one sample into an open file (with parts: writes the n texts
 * given, a BVH made in parts) and ends it. Its bytes go out before the transaction is
 * touched, which happens under lock when there is one (the fanout's tasks share it). */
static int write_file(kx_store_txn *t, kx_store_file *f, const kx_format_desc *fmt,
                      const kx_motion *m, const kx_option_set *opts, char *const *parts,
                      const size_t *part_len, int n_parts, uint64_t *bytes, pthread_mutex_t *lock,
                      kx_error *err) {
  kx_sink *sink = kx_store_sink(f);
  int rc = 0;
  if (parts) /* the texts outlive the file: the sink may keep them until its flush */
    for (int p = 0; p < n_parts && rc == 0; p++)
      rc = kx_sink_write_ref(sink, parts[p], part_len[p], err);
  else
    rc = fmt->export_fn(m, opts, sink, err);
  if (rc == 0)
    rc = kx_store_flush(t, f, err);
  *bytes += sink->bytes; /* before finish, which frees the file and its sink */
  kx_error ferr;
  if (lock)
    pthread_mutex_lock(lock);
  int frc = kx_store_finish(t, f, rc == 0, rc == 0 ? err : &ferr);
  if (lock)
    pthread_mutex_unlock(lock);
  return rc == 0 ? frc : -1;
}

/* One format of one sample into a new file of the transaction, one file at a time. */
static int write_one(kx_store_txn *t, const char *rel, const kx_format_desc *fmt,
                     const kx_motion *m, const kx_option_set *opts, uint64_t *bytes,
                     kx_error *err) {
  kx_store_file *f;
  if (kx_store_open(t, rel, &f, err) < 0)
    return -1;
  return write_file(t, f, fmt, m, opts, NULL, NULL, 0, bytes, NULL, err);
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


/* One sample through the fanout. The first two tasks build its motion and open its files
 * (so each starts as soon as a thread is free, the opens beside the build); then each
 * format's file is written, the split format's parts first, so that its file is written
 * while the other formats are still being made. A task that needs the motion and the
 * files waits for them: spinning briefly (a build is a fraction of a millisecond, a
 * thread's sleep and wake-up a good part of that), then on a condition variable. The
 * transaction is touched under `lock` only (a transaction belongs to one thread); a
 * file's bytes are written outside it. */
enum { FAN_BUILD = 0, FAN_OPEN = 1, FAN_PREP = 2 };
#define KX_FAN_SPIN_NS 200000

typedef struct fan_files {
  kx_store_txn *t;
  char *const *paths;
  const kx_format_desc *const *fmts;
  int nf;
  const kx_job *job;
  int sample;
  kx_motion *m;
  const kx_option_set *opts;
  pthread_mutex_t lock;
  pthread_cond_t ready_cv;
  atomic_int prep_left; /* of the build and the opens, how many have not returned */
  int build_rc;         /* set before prep_left drops */
  kx_error build_err;
  kx_store_file *file[KX_MAX_FORMATS]; /* opened and not yet taken by its writer */
  /* the format whose file failed first, -1 none; the tasks not yet started then skip
   * their work */
  atomic_int first_failed;
  kx_error first_err; /* its error, under lock */
  int n_tasks;
  int task_fmt[KX_FAN_TASKS], task_part[KX_FAN_TASKS]; /* part -1: the whole file */
  uint64_t bytes[KX_MAX_FORMATS];
  int split_fmt, n_parts; /* the format made in parts (-1 none) */
  atomic_int parts_left;
  char *part[KX_BVH_PARTS];
  size_t part_len[KX_BVH_PARTS];
  /* the build's parallel parts (kx_job.sample_on), one at a time: chunks any thread
   * waiting for the motion takes (side_on says there may be some; the rest under side_mu) */
  atomic_int side_on;
  pthread_mutex_t side_mu;
  void (*side_task)(void *arg, int i);
  void *side_arg;
  int side_n, side_next;
  atomic_int side_left;   /* chunks not yet returned */
  pthread_cond_t side_cv; /* the last chunk's return, for a builder that stopped spinning */
} fan_files;

/* Under ff->lock. */
static void fan_fail_locked(fan_files *ff, int f, const kx_error *err) {
  int none = -1;
  if (atomic_compare_exchange_strong(&ff->first_failed, &none, f))
    ff->first_err = *err;
}

static void fan_fail(fan_files *ff, int f, const kx_error *err) {
  pthread_mutex_lock(&ff->lock);
  fan_fail_locked(ff, f, err);
  pthread_mutex_unlock(&ff->lock);
}

static void fan_prep_done(fan_files *ff) {
  pthread_mutex_lock(&ff->lock);
  atomic_fetch_sub(&ff->prep_left, 1);
  pthread_cond_broadcast(&ff->ready_cv);
  pthread_mutex_unlock(&ff->lock);
}

/* A spin for a wait on another of the fanout's threads (none when the fanout says the
 * CPUs are wanted elsewhere). */
static kx_spin fan_spin(const fan_files *ff) {
  const kx_job_fanout *fo = ff->job->fanout;
  return kx_spin_start(KX_FAN_SPIN_NS, fo->spin_ok, fo->ctx);
}

/* Runs the build's chunks not yet taken. */
static void side_claim(fan_files *ff) {
  for (;;) {
    pthread_mutex_lock(&ff->side_mu);
    const int i = ff->side_next < ff->side_n ? ff->side_next++ : -1;
    void (*task)(void *, int) = ff->side_task;
    void *arg = ff->side_arg;
    pthread_mutex_unlock(&ff->side_mu);
    if (i < 0)
      return;
    task(arg, i);
    if (atomic_fetch_sub(&ff->side_left, 1) == 1) {
      pthread_mutex_lock(&ff->side_mu);
      pthread_cond_broadcast(&ff->side_cv);
      pthread_mutex_unlock(&ff->side_mu);
    }
  }
}

/* The par of kx_job.sample_on: the chunks go to the threads spinning in fan_ready, the
 * builder takes what they have not, then waits for theirs (each a few tens of
 * microseconds: a short spin, then the condition variable, for a helper that lost its
 * CPU to another process). */
static void side_run(void *ctx, int n, void (*task)(void *arg, int i), void *arg) {
  fan_files *ff = ctx;
  pthread_mutex_lock(&ff->side_mu);
  ff->side_task = task, ff->side_arg = arg, ff->side_n = n, ff->side_next = 0;
  atomic_store(&ff->side_left, n);
  atomic_store(&ff->side_on, 1);
  pthread_mutex_unlock(&ff->side_mu);
  side_claim(ff);
  kx_spin spin = fan_spin(ff);
  while (atomic_load(&ff->side_left) > 0 && kx_spin_more(&spin)) {
  }
  pthread_mutex_lock(&ff->side_mu);
  while (atomic_load(&ff->side_left) > 0) pthread_cond_wait(&ff->side_cv, &ff->side_mu);
  atomic_store(&ff->side_on, 0); /* every chunk has returned: nothing to look for */
  pthread_mutex_unlock(&ff->side_mu);
}

/* Waits for the motion and the files, taking the build's chunks meanwhile; 1 when the
 * export goes on. */
static int fan_ready(fan_files *ff) {
  if (atomic_load(&ff->prep_left) > 0) {
    kx_spin spin = fan_spin(ff);
    do { /* the build's chunks published so far are taken even without a spin */
      if (atomic_load(&ff->side_on))
        side_claim(ff);
    } while (atomic_load(&ff->prep_left) > 0 && kx_spin_more(&spin));
    pthread_mutex_lock(&ff->lock);
    while (atomic_load(&ff->prep_left) > 0) pthread_cond_wait(&ff->ready_cv, &ff->lock);
    pthread_mutex_unlock(&ff->lock);
  }
  return ff->build_rc == 0 && atomic_load(&ff->first_failed) < 0;
}

/* The motion, and in how many parts its BVH is made: 1 (the whole file, streamed) when
 * it is too short for two parts or too long to hold as text. */
static void fan_build(fan_files *ff) {
  kx_error_clear(&ff->build_err);
  const kx_job *job = ff->job;
  const kx_job_fanout side = {.run = side_run, .ctx = ff};
  ff->build_rc = job->sample_on != NULL
                     ? job->sample_on(job->ctx, ff->sample, &side, ff->m, &ff->build_err)
                     : job->sample(job->ctx, ff->sample, ff->m, &ff->build_err);
  if (ff->build_rc == 0 && ff->split_fmt >= 0) {
    const int T = ff->m->T;
    int parts = T / KX_BVH_PART_FRAMES;
    parts = parts < KX_BVH_PARTS ? parts : KX_BVH_PARTS;
    ff->n_parts = parts >= 2 && T <= KX_BVH_SPLIT_MAX_FRAMES ? parts : 1;
    atomic_store(&ff->parts_left, ff->n_parts);
  }
  fan_prep_done(ff);
}

/* Every file in table order; the first that cannot be opened stops the rest. */
static void fan_open(fan_files *ff) {
  pthread_mutex_lock(&ff->lock);
  for (int f = 0; f < ff->nf; f++) {
    kx_error err;
    kx_error_clear(&err);
    if (kx_store_open(ff->t, ff->paths[f], &ff->file[f], &err) < 0) {
      ff->file[f] = NULL;
      fan_fail_locked(ff, f, &err);
      break;
    }
  }
  pthread_mutex_unlock(&ff->lock);
  fan_prep_done(ff);
}

/* Format f's file, taken by the one task that writes it. */
static kx_store_file *fan_take(fan_files *ff, int f) {
  kx_store_file *file = ff->file[f];
  ff->file[f] = NULL;
  return file;
}

/* One part of the split format; the last one done writes the file from all of them. */
static void fan_part(fan_files *ff, int p) {
  const int f = ff->split_fmt;
  kx_error err;
  kx_error_clear(&err);
  if (p >= ff->n_parts)
    return;
  if (ff->n_parts == 1) {
    if (write_file(ff->t, fan_take(ff, f), ff->fmts[f], ff->m, ff->opts, NULL, NULL, 0,
                   &ff->bytes[f], &ff->lock, &err) < 0)
      fan_fail(ff, f, &err);
    return;
  }
  if (atomic_load(&ff->first_failed) < 0 &&
      kx_bvh_part(ff->m, ff->opts, p, ff->n_parts, &ff->part[p], &ff->part_len[p], &err) < 0)
    fan_fail(ff, f, &err);
  if (atomic_fetch_sub(&ff->parts_left, 1) != 1 || atomic_load(&ff->first_failed) >= 0)
    return;
  if (write_file(ff->t, fan_take(ff, f), ff->fmts[f], ff->m, ff->opts, ff->part, ff->part_len,
                 ff->n_parts, &ff->bytes[f], &ff->lock, &err) < 0)
    fan_fail(ff, f, &err);
}

static void fan_task(void *arg, int i) {
  fan_files *ff = arg;
  if (i == FAN_BUILD || i == FAN_OPEN) {
    (i == FAN_BUILD ? fan_build : fan_open)(ff);
    return;
  }
  if (!fan_ready(ff))
    return;
  i -= FAN_PREP;
  const int f = ff->task_fmt[i];
  if (ff->task_part[i] >= 0) {
    fan_part(ff, ff->task_part[i]);
    return;
  }
  if (atomic_load(&ff->first_failed) >= 0)
    return;
  kx_error err;
  kx_error_clear(&err);
  if (write_file(ff->t, fan_take(ff, f), ff->fmts[f], ff->m, ff->opts, NULL, NULL, 0, &ff->bytes[f],
                 &ff->lock, &err) < 0)
    fan_fail(ff, f, &err);
}

/* The writing tasks: the first BVH that can be split as KX_BVH_PARTS part tasks (how many
 * of them work is known once the motion is built, fan_build), then every other format's
 * file in table order. */
static void fan_plan(fan_files *ff) {
  ff->split_fmt = -1;
  for (int f = 0; f < ff->nf && ff->split_fmt < 0; f++)
    if (ff->fmts[f]->export_fn == kx_export_bvh && kx_bvh_parts_ok(ff->opts)) {
      ff->split_fmt = f;
      for (int p = 0; p < KX_BVH_PARTS; p++, ff->n_tasks++)
        ff->task_fmt[ff->n_tasks] = f, ff->task_part[ff->n_tasks] = p;
    }
  for (int f = 0; f < ff->nf; f++)
    if (f != ff->split_fmt)
      ff->task_fmt[ff->n_tasks] = f, ff->task_part[ff->n_tasks++] = -1;
}

/* Builds sample s into *m and writes every format of it through the fanout; *built says
 * whether *m holds a motion to free. On failure *err is the build's error, else that of
 * the file that failed first (when the disk fills up under two files at once, the one
 * that ran into it first); the files left open are ended unfinished, for the abort. */
static int write_sample_fanout(const kx_job *job, int s, kx_store_txn *t, char *const *paths,
                               const kx_option_set *opts, kx_motion *m, int *built, uint64_t *bytes,
                               kx_error *err) {
  *built = 0;
  fan_files *ff = calloc(1, sizeof *ff);
  if (ff == NULL)
    return kx_fail(err, KX_E_INTERNAL, "out of memory for %d files", job->n_formats);
  *ff = (fan_files){.t = t,
                    .paths = paths,
                    .fmts = job->formats,
                    .nf = job->n_formats,
                    .job = job,
                    .sample = s,
                    .m = m,
                    .opts = opts,
                    .build_rc = -1};
  pthread_mutex_init(&ff->lock, NULL);
  pthread_cond_init(&ff->ready_cv, NULL);
  atomic_init(&ff->prep_left, FAN_PREP);
  atomic_init(&ff->first_failed, -1);
  atomic_init(&ff->parts_left, 0);
  atomic_init(&ff->side_on, 0);
  atomic_init(&ff->side_left, 0);
  pthread_mutex_init(&ff->side_mu, NULL);
  pthread_cond_init(&ff->side_cv, NULL);
  fan_plan(ff);
  job->fanout->run(job->fanout->ctx, FAN_PREP + ff->n_tasks, fan_task, ff);
  for (int f = 0; f < ff->nf; f++) {
    *bytes += ff->bytes[f];
    kx_error ignored;
    if (ff->file[f] != NULL)
      kx_store_finish(t, ff->file[f], 0, &ignored);
  }
  int first = atomic_load(&ff->first_failed);
  *built = ff->build_rc == 0;
  if (ff->build_rc != 0)
    *err = ff->build_err;
  else if (first >= 0)
    *err = ff->first_err;
  int rc = ff->build_rc != 0 || first >= 0 ? -1 : 0;
  for (int p = 0; p < KX_BVH_PARTS; p++) free(ff->part[p]);
  pthread_cond_destroy(&ff->ready_cv);
  pthread_cond_destroy(&ff->side_cv);
  pthread_mutex_destroy(&ff->side_mu);
  pthread_mutex_destroy(&ff->lock);
  free(ff);
  return rc;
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
  const int fanned = use_fanout(job, store, nf, opts);
  for (int s = 0; s < job->samples; s++) {
    kx_motion m;
    int built = 0, rc = 0;
    if (fanned) {
      rc = write_sample_fanout(job, s, t, res->paths + s * nf, opts, &m, &built, &res->bytes, err);
    } else {
      rc = job->sample(job->ctx, s, &m, err);
      built = rc == 0;
      for (int f = 0; f < nf && rc == 0; f++)
        rc = write_one(t, res->paths[s * nf + f], fmts[f], &m, opts, &res->bytes, err);
    }
    if (built && s == 0)
      res->frames = (uint32_t)m.T;
    if (built)
      kx_motion_free(&m);
    if (rc < 0)
      goto fail;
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
