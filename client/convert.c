/* kimodo-export convert: each input is imported (import.h), resampled when asked (or to
 * 30 Hz, Kimodo's conversion rate, when it is more than 0.5 Hz away), completed with the
 * derived fields it lacks (derive.h) and exported by kx_job_run into a local store at
 * OUTDIR, all or nothing per file. Files convert on --jobs threads. */
#include "convert.h"

#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "convert_walk.h"
#include "derive.h"
#include "import.h"
#include "job.h"
#include "resample.h"

#define CONVERT_FPS 30.0 /* Kimodo converts to this rate */

const char kx_convert_usage[] =
    "usage: kimodo-export convert [-o OUTDIR | --output STEM] [--to FORMATS] [--from FORMAT]\n"
    "                             [--fps N] [--source-fps N] [--jobs N] [--overwrite]\n"
    "                             [--keep-going] [--no-complete] [--bvh-rest auto|bones|standard]\n"
    "                             [--csv-xyzw] [--amass-y-up] [format options] INPUT...\n"
    "Converts Kimodo NPZ, SOMA BVH, G1 CSV and AMASS NPZ files (or folders of them, walked\n"
    "recursively) to the formats named by --to (npz,bvh,csv,amass; default: the skeleton's\n"
    "defaults), without a daemon. Each file is all or nothing; folders keep their layout\n"
    "under OUTDIR (default .). Exit status: 0 all converted, 1 usage error, 2 a file failed.\n";

typedef struct conv {
  /* settings */
  const char *outdir, *output;
  const char *formats[KX_MAX_FORMATS];
  int n_formats, overwrite, keep_going, complete, jobs;
  double fps;
  kx_import_format from;
  kx_import_options iopts;
  kx_option_set opts;
  kx_store *store;
  kx_inputs in;
  /* shared by the workers */
  pthread_mutex_t mu;
  int next, done, failed, stop;
  char **errors; /* per input, NULL when fine */
  struct timespec start;
} conv;

static double since(const struct timespec *t0) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)(t.tv_sec - t0->tv_sec) + (double)(t.tv_nsec - t0->tv_nsec) / 1e9;
}

static int take_sample(void *ctx, int s, kx_motion *out, kx_error *err) {
  kx_imported *im = ctx;
  if (s < 0 || s >= im->n) return kx_fail(err, KX_E_INTERNAL, "no sample %d", s);
  *out = im->motions[s]; /* the job frees it */
  memset(&im->motions[s], 0, sizeof im->motions[s]);
  return 0;
}

static int convert_one(conv *c, const kx_input *f, kx_error *err) {
  kx_imported im;
  if (kx_import_file(f->path, c->from, &c->iopts, &im, err) != 0) return -1;
  int rc = 0;
  for (int s = 0; rc == 0 && s < im.n; s++) {
    kx_motion *m = &im.motions[s];
    double target = c->fps > 0 ? c->fps : fabs(m->fps - CONVERT_FPS) > 0.5 ? CONVERT_FPS : 0;
    if (target > 0) rc = kx_motion_resample(m, target, err);
    else if (c->complete) rc = kx_motion_complete(m, 0, err);
  }
  if (rc == 0) {
    kx_job job = {im.skeleton, c->output ? c->output : f->stem, c->overwrite, c->n_formats > 0,
                  c->n_formats, c->formats, &c->opts, im.n, take_sample, &im, NULL};
    kx_job_result res;
    rc = kx_job_run(c->store, &job, &res, err);
    if (rc == 0) kx_job_result_free(&res);
  }
  if (rc != 0 && strncmp(err->message, f->path, strlen(f->path)) != 0) {
    char msg[sizeof err->message];
    snprintf(msg, sizeof msg, "%s", err->message);
    kx_fail(err, err->code, "%s: %s", f->path, msg);
  }
  kx_imported_free(&im);
  return rc;
}

static void progress(conv *c) {
  double t = since(&c->start), rate = t > 0 ? c->done / t : 0;
  int left = c->in.n - c->done;
  fprintf(stderr, "\r%d/%d  %.1f files/s  ETA %.0f s  ", c->done, c->in.n, rate,
          rate > 0 ? left / rate : 0.0);
}

static void *worker(void *arg) {
  conv *c = arg;
  const int tty = isatty(2);
  for (;;) {
    pthread_mutex_lock(&c->mu);
    if (c->stop || c->next >= c->in.n) {
      pthread_mutex_unlock(&c->mu);
      return NULL;
    }
    int i = c->next++;
    pthread_mutex_unlock(&c->mu);
    kx_error err = {0};
    int rc = convert_one(c, &c->in.v[i], &err);
    pthread_mutex_lock(&c->mu);
    c->done++;
    if (rc != 0) {
      c->failed++;
      c->errors[i] = strdup(err.message);
      if (!c->keep_going) c->stop = 1;
    }
    if (tty) progress(c);
    pthread_mutex_unlock(&c->mu);
  }
}

static int usage(const char *msg) {
  fprintf(stderr, "kimodo-export convert: %s\n\n%s", msg, kx_convert_usage);
  return 1;
}

/* --name for a format option of the table ('-' for '_'); its index or -1. */
static int format_option(const char *arg) {
  if (strncmp(arg, "--", 2) != 0) return -1;
  char name[64];
  snprintf(name, sizeof name, "%s", arg + 2);
  for (char *p = name; *p; p++)
    if (*p == '-') *p = '_';
  return kx_option_index(name);
}

static int parse(conv *c, int argc, char **argv, char ***inputs, int *n_inputs) {
  static char formats_buf[256];
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i];
    const char *v = i + 1 < argc ? argv[i + 1] : NULL;
    int opt;
    kx_error err = {0};
#define VALUE() (v ? (i++, v) : NULL)
    if (strcmp(a, "-h") == 0 || strcmp(a, "--help") == 0) {
      fputs(kx_convert_usage, stdout);
      exit(0);
    } else if (strcmp(a, "-o") == 0 || strcmp(a, "--outdir") == 0) {
      if (!(c->outdir = VALUE())) return usage("-o: expected a folder");
    } else if (strcmp(a, "--output") == 0) {
      if (!(c->output = VALUE())) return usage("--output: expected a stem");
    } else if (strcmp(a, "--to") == 0) {
      if (!VALUE()) return usage("--to: expected formats");
      snprintf(formats_buf, sizeof formats_buf, "%s", v);
      c->n_formats = 0;
      for (char *t = strtok(formats_buf, ","); t; t = strtok(NULL, ",")) {
        if (c->n_formats == KX_MAX_FORMATS) return usage("--to: too many formats");
        for (int k = 0; k < c->n_formats; k++)
          if (strcmp(c->formats[k], t) == 0) return usage("--to: a format named twice");
        c->formats[c->n_formats++] = t;
      }
    } else if (strcmp(a, "--from") == 0) {
      if (!VALUE() || (c->from = kx_import_format_from_name(v)) == KX_IMPORT_COUNT)
        return usage("--from: expected npz, bvh, csv or amass");
    } else if (strcmp(a, "--fps") == 0 || strcmp(a, "--source-fps") == 0) {
      char *e;
      double d = VALUE() ? strtod(v, &e) : 0;
      if (!v || *e || !(d > 0) || !isfinite(d) || d > 1e6) return usage("--fps: expected a positive rate");
      if (a[2] == 'f') c->fps = d;
      else c->iopts.source_fps = d;
    } else if (strcmp(a, "--jobs") == 0) {
      c->jobs = VALUE() ? atoi(v) : 0;
      if (c->jobs < 1 || c->jobs > 256) return usage("--jobs: expected 1 to 256");
    } else if (strcmp(a, "--overwrite") == 0) {
      c->overwrite = 1;
    } else if (strcmp(a, "--keep-going") == 0) {
      c->keep_going = 1;
    } else if (strcmp(a, "--no-complete") == 0) {
      c->complete = 0;
    } else if (strcmp(a, "--complete") == 0) {
      c->complete = 1;
    } else if (strcmp(a, "--csv-xyzw") == 0) {
      c->iopts.csv_xyzw = 1;
    } else if (strcmp(a, "--amass-y-up") == 0) {
      c->iopts.amass_y_up = 1;
    } else if (strcmp(a, "--bvh-rest") == 0) {
      if (!VALUE()) return usage("--bvh-rest: expected auto, bones or standard");
      if (strcmp(v, "auto") == 0) c->iopts.bvh_rest = KX_BVH_REST_AUTO;
      else if (strcmp(v, "bones") == 0) c->iopts.bvh_rest = KX_BVH_REST_BONES;
      else if (strcmp(v, "standard") == 0) c->iopts.bvh_rest = KX_BVH_REST_STANDARD;
      else return usage("--bvh-rest: expected auto, bones or standard");
    } else if ((opt = format_option(a)) >= 0) {
      const kx_option_desc *d = kx_option_at(opt);
      int rc = d->type == KX_OPT_BOOL ? kx_options_set_bool(&c->opts, d->name, 1, &err)
               : VALUE()             ? kx_options_set_text(&c->opts, d->name, v, &err)
                                     : kx_fail(&err, KX_E_BAD_REQUEST, "%s: expected a value", a);
      if (rc != 0) return usage(err.message);
    } else if (a[0] == '-' && a[1]) {
      char msg[128];
      snprintf(msg, sizeof msg, "unknown option '%.60s'", a);
      return usage(msg);
    } else {
      *inputs = argv + i;
      *n_inputs = argc - i;
      return 0;
    }
#undef VALUE
  }
  return usage("no INPUT given");
}

int kx_cli_convert(int argc, char **argv) {
  conv *c = calloc(1, sizeof *c);
  if (!c) return 1;
  c->outdir = ".";
  c->complete = 1;
  long cpus = sysconf(_SC_NPROCESSORS_ONLN);
  c->jobs = cpus > 0 ? (int)cpus : 1;
  kx_options_init(&c->opts);
  char **inputs = NULL;
  int n_inputs = 0, status = 1;
  kx_error err = {0};
  if (parse(c, argc, argv, &inputs, &n_inputs) != 0) goto out;
  if (kx_inputs_collect(&c->in, inputs, n_inputs, &err) != 0) {
    fprintf(stderr, "kimodo-export convert: %s\n", err.message);
    goto out;
  }
  if (c->output && c->in.n != 1) {
    usage("--output STEM takes exactly one input file");
    goto out;
  }
  if (kx_store_local_open(c->outdir, 0, &c->store, &err) != 0 ||
      kx_store_recover(c->store, &err) < 0) {
    fprintf(stderr, "kimodo-export convert: %s\n", err.message);
    goto out;
  }
  c->errors = calloc((size_t)c->in.n + 1, sizeof *c->errors);
  pthread_mutex_init(&c->mu, NULL);
  clock_gettime(CLOCK_MONOTONIC, &c->start);
  int nt = c->jobs < c->in.n ? c->jobs : c->in.n;
  pthread_t *th = calloc((size_t)nt + 1, sizeof *th);
  int started = 0;
  for (; th && started < nt; started++)
    if (pthread_create(&th[started], NULL, worker, c) != 0) break;
  if (started == 0) worker(c); /* no thread could start: convert here */
  for (int i = 0; i < started; i++) pthread_join(th[i], NULL);
  free(th);
  if (isatty(2) && c->in.n) fputc('\n', stderr);
  const int converted = c->done - c->failed, skipped = c->in.n - c->done;
  fprintf(stderr, "converted %d, skipped %d, failed %d, %.2f s\n", converted, skipped,
          c->failed, since(&c->start));
  for (int i = 0; i < c->in.n; i++)
    if (c->errors[i]) fprintf(stderr, "failed: %s\n", c->errors[i]);
  status = c->failed || skipped ? 2 : 0;
  pthread_mutex_destroy(&c->mu);
out:
  if (c->errors)
    for (int i = 0; i < c->in.n; i++) free(c->errors[i]);
  free(c->errors);
  if (c->store) kx_store_close(c->store);
  kx_inputs_free(&c->in);
  free(c);
  return status;
}
