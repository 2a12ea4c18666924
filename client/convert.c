/* kimodo-export convert: each input is imported (import.h), resampled when asked (or to
 * 30 Hz, Kimodo's conversion rate, when it is more than 0.5 Hz away), completed with the
 * derived fields it lacks (derive.h) and exported by kx_job_run into a local store at
 * OUTDIR, all or nothing per file. Files convert on --jobs threads. */
#include "convert.h"

#include <getopt.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "cli_connect.h"
#include "convert_heap.h"
#include "convert_s3.h"
#include "convert_walk.h"
#include "format_flags.h"
#include "import/import.h"
#include "import_flags.h"
#include "job/job.h"
#include "progress.h"
#include "export/qpos_csv.h"
#include "motion/prepare.h"
#include "motion/skeleton.h"
#include "store/path.h"
#include "common/error_text.h"
#include "job/shard.h"

#define CONVERT_FPS 30.0 /* Kimodo converts to this rate */

const char kx_convert_usage[] =
    "usage: kimodo-export convert [-o OUTDIR | --output STEM] [--to FORMATS] [--from FORMAT]\n"
    "                             [--fps N] [--source-fps N] [--jobs N] [--overwrite]\n"
    "                             [--keep-going] [--no-complete] [--max-input BYTES]\n"
    "                             [--shard K/N] [--s3-endpoint URL] [--s3-region R]\n"
    "                             [--s3-credentials-file F] [--s3-virtual-hosted]\n"
    "                             [import options] [format options] INPUT...\n"
    "Converts Kimodo NPZ, SOMA BVH, G1 CSV and AMASS NPZ files (or folders of them, walked\n"
    "recursively) to the formats named by --to (npz,bvh,csv,amass,glb,fbx,tracker, or\n"
    "all), each file to those of them its skeleton has (the summary lists what it left\n"
    "out; a format no input has is an error); default: the skeleton's defaults. No daemon\n"
    "is needed.\n"
    "Each file is all or nothing. One folder keeps its layout under OUTDIR (default .);\n"
    "several keep their own names too (like cp -r a b OUT/); s3://BUCKET/PREFIX writes\n"
    "objects there, with the --s3-* flags or the AWS environment variables. An INPUT\n"
    "s3://BUCKET/PREFIX is read like a folder: the objects under the prefix (listed, every\n"
    "page), each by its suffix, named by its key under the prefix (s3://BUCKET/KEY: that\n"
    "one object); the same --s3-* flags. --shard K/N converts only the inputs whose\n"
    "path under their INPUT (extension kept) has a zlib crc32 that is K-1 modulo N\n"
    "(1 <= K <= N): N runs, K = 1..N, one per machine, convert every file once with no\n"
    "coordination (each lists the same inputs). --output STEM\n"
    "(one input) is a path, absolute or under OUTDIR. Inputs that would write to one stem\n"
    "(walk.bvh and walk.npz) are refused together, before anything is written, with\n"
    "--overwrite too. --max-input caps the bytes the files being converted may hold at\n"
    "once, all jobs together (default 1G; suffix K M G): a file's size and zip directory\n"
    "are checked before it is read in or inflated, and what its motions, resampling and\n"
    "export will allocate is taken of the cap before it is allocated and given back when\n"
    "the file is done, so a file too large for it is refused with the number.\n"
    "Each sample is resampled to --fps N (default: to 30 Hz when its rate is more than\n"
    "0.5 Hz away, unless the only format is the tracker, which resamples the file's own\n"
    "frames to --tracker-fps), else completed with the derived fields it lacks when the\n"
    "formats include npz, the one that writes them (--no-complete: as read).\n"
    "--from FORMAT reads every input as npz, bvh, csv or amass (default: each file's\n"
    "name and first bytes tell); --source-fps N is the inputs' rate, instead of what each\n"
    "file says (a BVH's Frame Time, an AMASS mocap_frame_rate; NPZ and CSV files: 30, a\n"
    "BONES-SEED CSV, told by its Frame,root_translateX,... header: 120);\n"
    "--jobs N converts N files at once (default: one per CPU); --keep-going goes on past a\n"
    "failed file.\n"
    "Exit status: 0 all converted, 1 usage error or none could start (an input not found,\n"
    "the output unusable), 2 a file failed.\n";

typedef struct conv {
  /* settings */
  const char *outdir, *output;
  const char *formats[KX_MAX_FORMATS];
  int n_formats, keep_going, jobs;
  kx_reqopts reqopts; /* the request options convert takes: complete (on by default), overwrite */
  double fps;
  kx_import_format from;
  kx_import_options iopts;
  kx_store_root_opts root; /* --s3-*: for an -o s3://BUCKET/PREFIX and s3:// inputs */
  kx_shard shard;          /* --shard K/N; n 0: every input */
  uint64_t input_left;     /* --max-input: what the files may still hold (input_budget.h) */
  kx_option_set opts;
  kx_store *store;
  int to_all; /* --to all: every format each file's skeleton has */
  kx_inputs in;
  int *clash;        /* per input: another input with the same output stem, -1 none */
  int *todo, n_todo; /* the inputs of the shard, in order */
  /* shared by the workers */
  pthread_mutex_t mu;
  int next, stop;
  int used[KX_MAX_FORMATS];                /* per --to format: files written in it */
  int left[KX_MAX_FORMATS][KX_SKEL_COUNT]; /* per --to format: files left out, by skeleton */
  kx_progress progress;
} conv;

static int take_sample(void *ctx, int s, kx_motion *out, kx_error *err) {
  kx_imported *im = ctx;
  if (s < 0 || s >= im->n)
    return kx_fail(err, KX_E_INTERNAL, "no sample %d", s);
  *out = im->motions[s]; /* the job frees it */
  memset(&im->motions[s], 0, sizeof im->motions[s]);
  return 0;
}

/* Every job reads within the one --max-input budget, taken atomically as files are read
 * (import/input_budget.h), so files read at once cannot both count on the same bytes. */
static int import_within(conv *c, const kx_input *f, int angles_as_read, int tracker_only,
                         int frames_unused, kx_imported *im, kx_error *err) {
  kx_import_options io = c->iopts;
  io.input_left = &c->input_left;
  io.g1_angles_as_read = angles_as_read;
  io.g1_tracker_only = tracker_only;
  io.frames_unused = frames_unused;
  return f->reader >= 0 ? kx_input_import_s3(&c->in, f, c->from, &io, im, err)
                        : kx_import_file(f->path, c->from, &io, im, err);
}

/* The formats of --to that the file's skeleton has (all of them with --to all, its
 * defaults without --to); the others are counted as left out for the summary. A file
 * none of them applies to gets nf 0: left out whole, not failed. */
static int file_formats(conv *c, kx_skel_id skel, const kx_format_desc **fmts, int *nf,
                        kx_error *err) {
  if (c->n_formats == 0 && !c->to_all)
    return kx_formats_resolve(skel, 0, NULL, 0, fmts, nf, err);
  const char *names[KX_MAX_FORMATS];
  int n = 0;
  pthread_mutex_lock(&c->mu);
  for (int i = 0; i < kx_format_count() && c->to_all; i++) {
    const kx_format_desc *d = kx_format_at(i);
    if (d->export_fn != NULL && (d->skeletons & KX_SKEL_BIT(skel)))
      names[n++] = d->name;
  }
  for (int i = 0; i < c->n_formats; i++) {
    if (kx_format_find(c->formats[i])->skeletons & KX_SKEL_BIT(skel)) {
      names[n++] = c->formats[i];
      c->used[i]++;
    } else {
      c->left[i][skel]++;
    }
  }
  pthread_mutex_unlock(&c->mu);
  *nf = 0;
  return n > 0 ? kx_formats_resolve(skel, 1, names, n, fmts, nf, err) : 0;
}

/* What --to left out, and why; 1 when a format of --to applied to no file at all. */
static int report_left_out(const conv *c) {
  int none = 0;
  for (int i = 0; i < c->n_formats; i++)
    for (int s = 0; s < KX_SKEL_COUNT; s++)
      if (c->left[i][s] > 0)
        fprintf(stderr, "left out: %s for %d %s file%s (%s has no %s)\n", c->formats[i],
                c->left[i][s], kx_skel_name((kx_skel_id)s), c->left[i][s] > 1 ? "s" : "",
                kx_skel_name((kx_skel_id)s), c->formats[i]);
  for (int i = 0; i < c->n_formats; i++) {
    int tried = c->used[i];
    for (int s = 0; s < KX_SKEL_COUNT; s++) tried += c->left[i][s];
    if (tried > 0 && c->used[i] == 0) {
      fprintf(stderr, "kimodo-export convert: --to %s: no input's skeleton has it\n",
              c->formats[i]);
      none = 1;
    }
  }
  return none;
}

/* What the formats file_formats would give for skel need of the motion: *derived, one
 * writes the derived fields; *kimodo_rate, one writes the motion's own frames (all but a
 * format of its own rate, the tracker); *rotations, one reads the hinge rotations' bits
 * (all but the tracker); *frames, one reads global_rot_mats or posed_joints beside
 * kimodo_local (all but BVH). When that cannot be told, all four, as always. */
static void formats_need(const conv *c, kx_skel_id skel, int *derived, int *kimodo_rate,
                         int *rotations, int *frames) {
  const kx_format_desc *fmts[KX_MAX_FORMATS];
  int n = 0;
  kx_error e = {0};
  *derived = *kimodo_rate = *rotations = *frames = 1;
  if (c->to_all)
    return;
  if (c->n_formats == 0 && kx_formats_resolve(skel, 0, NULL, 0, fmts, &n, &e) != 0)
    return;
  for (int i = 0; i < c->n_formats; i++) fmts[n++] = kx_format_find(c->formats[i]);
  *derived = *kimodo_rate = *rotations = *frames = 0;
  for (int i = 0; i < n; i++)
    if (fmts[i]->skeletons & KX_SKEL_BIT(skel)) {
      *derived |= fmts[i]->reads_derived;
      *kimodo_rate |= !fmts[i]->own_rate;
      *rotations |= !fmts[i]->angles_only;
      *frames |= fmts[i]->reads_frames;
    }
}

static int convert_one(conv *c, const kx_input *f, kx_error *err) {
  kx_imported im;
  int derived, kimodo_rate, rotations, frames; /* a CSV is a G1 motion: known before it is read */
  formats_need(c, KX_SKEL_G1SKEL34, &derived, &kimodo_rate, &rotations, &frames);
  /* only the tracker, and nothing to resample or derive: the reader may keep the root and
   * the angles alone (kx_motion.angles_only) */
  const int tracker_only = !rotations && !derived && !kimodo_rate && c->fps <= 0;
  /* the builder leaves only SOMA 30's frames unset (kx_motion_input.frames_unused); deriving
   * reads posed_joints, a resample remakes them */
  int derived30, rate30, rotations30, frames30;
  formats_need(c, KX_SKEL_SOMA30, &derived30, &rate30, &rotations30, &frames30);
  if (import_within(c, f, !rotations, tracker_only, !frames30 && !derived30, &im, err) != 0)
    return -1;
  int rc = 0, T_out = 0;
  /* what preparing and exporting take is held of --max-input with the motions, taken
   * before it is allocated (given back with them) */
  kx_import_options io = c->iopts;
  io.input_left = &c->input_left;
  formats_need(c, im.skeleton, &derived, &kimodo_rate, &rotations, &frames);
  for (int s = 0; rc == 0 && s < im.n; s++) {
    kx_motion *m = &im.motions[s];
    if (m->angles_only) { /* nothing to prepare; only angles_only formats (below) */
      T_out = m->T > T_out ? m->T : T_out;
      continue;
    }
    kx_prepare prep = {.resample_fps = c->fps > 0 ? c->fps
                                       : kimodo_rate && fabs(m->fps - CONVERT_FPS) > 0.5
                                           ? CONVERT_FPS
                                           : 0,
                       .complete = c->reqopts.complete,
                       .underived = !derived};
    int T2;
    const uint64_t need = kx_motion_prepare_bytes(m, &prep, &T2);
    T_out = T2 > T_out ? T2 : T_out;
    rc = kx_import_reserve(&io, &im, need, prep.resample_fps > 0 ? "resampling" : "deriving", err);
    if (rc == 0)
      rc = kx_motion_prepare(m, &prep, err);
  }
  const kx_format_desc *fmts[KX_MAX_FORMATS];
  int nf = 0;
  if (rc == 0)
    rc = file_formats(c, im.skeleton, fmts, &nf, err);
  for (int i = 0; rc == 0 && i < nf; i++)
    for (int s = 0; rc == 0 && s < im.n; s++)
      if (im.motions[s].angles_only && !fmts[i]->angles_only)
        rc = kx_fail(err, KX_E_INTERNAL,
                     "formats: %s needs the rotations a tracker-only read left out", fmts[i]->name);
  const char *stem = c->output ? c->output : f->stem;
  if (rc == 0 && nf > 0)
    rc = kx_import_reserve(
        &io, &im, kx_job_working_bytes(fmts, nf, (uint64_t)im.n, strlen(stem), (uint64_t)T_out),
        "exporting", err);
  if (rc == 0 && nf > 0) {
    kx_job job = {.skeleton = im.skeleton,
                  .output = stem,
                  .overwrite = c->reqopts.overwrite,
                  .n_formats = nf,
                  .formats = fmts,
                  .options = &c->opts,
                  .samples = im.n,
                  .sample = take_sample,
                  .ctx = &im};
    kx_job_result res;
    rc = kx_job_run(c->store, &job, &res, err);
    if (rc == 0)
      kx_job_result_free(&res);
    else if (err->code == KX_E_EXISTS)
      kx_error_exists_hint(err, "give --overwrite", res.n_existing);
  }
  if (rc != 0 && strncmp(err->message, f->path, strlen(f->path)) != 0) {
    char msg[sizeof err->message];
    snprintf(msg, sizeof msg, "%s", err->message);
    kx_fail(err, err->code, "%s: %s", f->path, msg);
  }
  kx_imported_free(&im);
  return rc;
}

static void *worker(void *arg) {
  conv *c = arg;
  for (;;) {
    pthread_mutex_lock(&c->mu);
    if (c->stop || c->next >= c->n_todo) {
      pthread_mutex_unlock(&c->mu);
      return NULL;
    }
    const int j = c->next++, i = c->todo[j];
    pthread_mutex_unlock(&c->mu);
    kx_error err = {0};
    const int clash = c->clash[i] >= 0;    /* refused before anything was written */
    const char *unread = c->in.v[i].error; /* a folder the walk could not read */
    int rc = unread  ? kx_fail(&err, KX_E_IO_ERROR, "%s", unread)
             : clash ? kx_inputs_clash_error(&c->in, i, c->clash[i], &err)
                     : convert_one(c, &c->in.v[i], &err);
    pthread_mutex_lock(&c->mu);
    kx_progress_file(&c->progress, j, rc != 0 ? err.message : NULL);
    if (rc != 0 && !c->keep_going && !clash && !unread)
      c->stop = 1;
    pthread_mutex_unlock(&c->mu);
  }
}

/* convert's request options: the table's, but complete is on, as Kimodo's conversion
 * always has the derived fields */
static void convert_defaults(kx_reqopts *o) {
  kx_reqopts_init(o);
  o->complete = 1;
}

void kx_convert_request_usage(FILE *f) {
  kx_reqopts d;
  convert_defaults(&d);
  kx_request_flags_usage(f, KX_REQOPT_CONVERT, &d);
}

static int usage(const char *msg) {
  fprintf(stderr, "kimodo-export convert: %s\n\n%s", msg, kx_convert_usage);
  return 1;
}

enum {
  C_OUTPUT = 256,
  C_TO,
  C_FROM,
  C_FPS,
  C_SOURCE_FPS,
  C_S3_ENDPOINT,
  C_S3_REGION,
  C_S3_CREDENTIALS,
  C_S3_VIRTUAL_HOSTED,
  C_MAX_INPUT,
  C_JOBS,
  C_KEEP_GOING,
  C_SHARD,
};

static int parse_rate(const char *v, double *out) {
  char *e;
  double d = strtod(v, &e);
  if (e == v || *e || !(d > 0) || !isfinite(d) || d > 1e6)
    return -1;
  *out = d;
  return 0;
}

/* getopt_long, as push parses: options may follow the inputs, --NAME=VALUE works. */
static int parse(conv *c, int argc, char **argv, char ***inputs, int *n_inputs) {
  static const struct option fixed[] = {
      {"outdir", required_argument, NULL, 'o'},
      {"output", required_argument, NULL, C_OUTPUT},
      {"to", required_argument, NULL, C_TO},
      {"from", required_argument, NULL, C_FROM},
      {"fps", required_argument, NULL, C_FPS},
      {"source-fps", required_argument, NULL, C_SOURCE_FPS},
      {"s3-endpoint", required_argument, NULL, C_S3_ENDPOINT},
      {"s3-region", required_argument, NULL, C_S3_REGION},
      {"s3-credentials-file", required_argument, NULL, C_S3_CREDENTIALS},
      {"s3-virtual-hosted", no_argument, NULL, C_S3_VIRTUAL_HOSTED},
      {"max-input", required_argument, NULL, C_MAX_INPUT},
      {"jobs", required_argument, NULL, C_JOBS},
      {"keep-going", no_argument, NULL, C_KEEP_GOING},
      {"shard", required_argument, NULL, C_SHARD},
      {"help", no_argument, NULL, 'h'},
      {NULL, 0, NULL, 0},
  };
  struct option longopts[sizeof fixed / sizeof *fixed + KX_FLAG_LONGOPTS];
  kx_flags_longopts(fixed, KX_REQOPT_CONVERT, longopts);
  static char formats_buf[256];
  char msg[160];
  kx_error err = {0};
  optind = 1;
  opterr = 0;
  int ch;
  while ((ch = getopt_long(argc, argv, ":ho:", longopts, NULL)) != -1) {
    switch (ch) {
    case 'h':
      fputs(kx_convert_usage, stdout);
      kx_convert_request_usage(stdout);
      fputs("import options:\n", stdout);
      kx_import_flags_usage(stdout);
      kx_format_flags_usage(stdout);
      exit(0);
    case 'o':
      c->outdir = optarg;
      break;
    case C_OUTPUT:
      c->output = optarg;
      break;
    case C_TO:
      if (strlen(optarg) >= sizeof formats_buf)
        return usage("--to: the list is too long");
      snprintf(formats_buf, sizeof formats_buf, "%s", optarg);
      if ((c->n_formats =
               kx_format_list_split(formats_buf, "--to", c->formats, KX_MAX_FORMATS, &err)) < 0)
        return usage(err.message);
      if (c->n_formats == 0)
        return usage("--to: expected formats");
      if (c->n_formats == 1 && strcmp(c->formats[0], "all") == 0) {
        c->to_all = 1, c->n_formats = 0;
        break;
      }
      for (int i = 0; i < c->n_formats; i++) {
        const kx_format_desc *d = kx_format_find(c->formats[i]);
        if (d == NULL || d->export_fn == NULL) {
          snprintf(msg, sizeof msg, "--to: '%.40s' is not a format (%s, or all)", c->formats[i],
                   "npz, bvh, csv, amass, glb");
          return usage(msg);
        }
        for (int k = 0; k < i; k++)
          if (strcmp(c->formats[k], c->formats[i]) == 0)
            return usage("--to: a format named twice");
      }
      break;
    case C_FROM:
      if ((c->from = kx_import_format_from_name(optarg)) == KX_IMPORT_COUNT)
        return usage("--from: expected npz, bvh, csv or amass");
      break;
    case C_FPS:
    case C_SOURCE_FPS:
      if (parse_rate(optarg, ch == C_FPS ? &c->fps : &c->iopts.source_fps) < 0)
        return usage(ch == C_FPS ? "--fps: expected a positive rate"
                                 : "--source-fps: expected a positive rate");
      break;
    case C_S3_ENDPOINT:
      c->root.s3_endpoint = optarg;
      break;
    case C_S3_REGION:
      c->root.s3_region = optarg;
      break;
    case C_S3_CREDENTIALS:
      c->root.s3_credentials_file = optarg;
      break;
    case C_S3_VIRTUAL_HOSTED:
      c->root.s3_virtual_hosted = 1;
      break;
    case C_MAX_INPUT:
      if (kx_cli_parse_bytes(optarg, &c->input_left) < 0)
        return usage("--max-input: expected bytes above 0 (suffix K, M or G)");
      break;
    case C_JOBS: {
      char *e;
      long j = strtol(optarg, &e, 10);
      if (e == optarg || *e || j < 1 || j > 256)
        return usage("--jobs: expected 1 to 256");
      c->jobs = (int)j;
      break;
    }
    case C_KEEP_GOING:
      c->keep_going = 1;
      break;
    case C_SHARD:
      if (kx_shard_parse(optarg, "--shard", &c->shard, &err) < 0)
        return usage(err.message);
      break;
    default: {
      int t = kx_flags_take(ch, optarg, &c->reqopts, &c->opts, &c->iopts, &err);
      if (t < 0)
        return usage(err.message);
      if (t > 0)
        break;
      kx_flags_getopt_error(ch, argv, msg, sizeof msg);
      return usage(msg);
    }
    }
  }
  if (optind >= argc)
    return usage("no INPUT given");
  *inputs = argv + optind;
  *n_inputs = argc - optind;
  return 0;
}

/* Every input, local or s3://, as the arguments name them. */
static int collect(conv *c, char **args, int n, kx_error *err) {
  kx_inputs_init(&c->in);
  for (int i = 0; i < n; i++)
    if ((kx_store_root_is_s3(args[i])
             ? kx_inputs_add_s3(&c->in, args[i], n > 1, &c->root, 0, err)
             : kx_inputs_add_arg(&c->in, args[i], n > 1, "kimodo-export convert", err)) != 0)
      return -1;
  return 0;
}

/* The inputs of --shard (all without it), chosen once every input is known: clashes are
 * found among all of them first, so each run refuses the same pairs. */
static int select_shard(conv *c) {
  c->todo = malloc(sizeof *c->todo * (size_t)(c->in.n ? c->in.n : 1));
  if (c->todo == NULL)
    return -1;
  for (int i = 0; i < c->in.n; i++)
    if (kx_shard_keeps(&c->shard, c->in.v[i].rel))
      c->todo[c->n_todo++] = i;
  if (c->shard.n > 0)
    fprintf(stderr, "kimodo-export convert: shard %u/%u: %d of %d input%s\n", c->shard.k,
            c->shard.n, c->n_todo, c->in.n, c->in.n == 1 ? "" : "s");
  return 0;
}

int kx_cli_convert(int argc, char **argv) {
  conv *c = calloc(1, sizeof *c);
  if (!c)
    return 1;
  c->outdir = ".";
  convert_defaults(&c->reqopts);
  c->input_left = KX_CLI_DEFAULT_MAX_INPUT;
  long cpus = sysconf(_SC_NPROCESSORS_ONLN);
  c->jobs = cpus > 0 ? (int)cpus : 1;
  kx_options_init(&c->opts);
  char **inputs = NULL;
  int n_inputs = 0, status = 1;
  kx_error err = {0};
  if (parse(c, argc, argv, &inputs, &n_inputs) != 0)
    goto out;
  kx_convert_heap_start();
  /* a CSV's angles follow the rule its CSVs are written with: one flag for both ways */
  c->iopts.g1_rule = kx_qpos_csv_rule(&c->opts);
  if (collect(c, inputs, n_inputs, &err) != 0) {
    fprintf(stderr, "kimodo-export convert: %s\n", err.message);
    goto out;
  }
  if (c->output && c->in.n != 1) {
    usage("--output STEM takes exactly one input file");
    goto out;
  }
  /* a local path is the user's own: an absolute --output is a folder and a stem in it */
  char outdir_buf[KX_PATH_MAX];
  if (c->output && c->output[0] == '/' && !kx_store_root_is_s3(c->outdir)) {
    const char *slash = strrchr(c->output, '/');
    size_t n = slash == c->output ? 1 : (size_t)(slash - c->output);
    if (n >= sizeof outdir_buf || slash[1] == '\0') {
      usage("--output: expected a file stem, not a folder");
      goto out;
    }
    memcpy(outdir_buf, c->output, n);
    outdir_buf[n] = '\0';
    c->outdir = outdir_buf;
    c->output = slash + 1;
  }
  if (kx_inputs_clashes(&c->in, c->output, &c->clash, &err) != 0) {
    fprintf(stderr, "kimodo-export convert: %s\n", err.message);
    goto out;
  }
  if (select_shard(c) != 0) {
    fprintf(stderr, "kimodo-export convert: out of memory\n");
    goto out;
  }
  /* a folder is ours while its lock is held, so its leftovers are swept; a bucket's
   * incomplete uploads may be a live daemon's, so they are left alone */
  if (kx_store_open_root(c->outdir, &c->root, &c->store, &err) != 0 ||
      (!kx_store_root_is_s3(c->outdir) && kx_store_recover(c->store, &err) < 0)) {
    fprintf(stderr, "kimodo-export convert: %s\n", err.message);
    goto out;
  }
  if (kx_progress_start(&c->progress, "converted", c->n_todo) != 0) {
    fprintf(stderr, "kimodo-export convert: out of memory\n");
    goto out;
  }
  pthread_mutex_init(&c->mu, NULL);
  /* this thread is one of the jobs: its stack and heap are already faulted in */
  int nt = c->jobs < c->n_todo ? c->jobs : c->n_todo;
  pthread_t *th = calloc((size_t)nt + 1, sizeof *th);
  int started = 0;
  for (; th && started < nt - 1; started++)
    if (pthread_create(&th[started], NULL, worker, c) != 0)
      break; /* fewer jobs, as many as could start */
  worker(c);
  for (int i = 0; i < started; i++) pthread_join(th[i], NULL);
  free(th);
  status = kx_progress_finish(&c->progress);
  if (report_left_out(c) && status == 0)
    status = 2;
  pthread_mutex_destroy(&c->mu);
out:
  if (c->store)
    kx_store_close(c->store);
  kx_inputs_free(&c->in);
  free(c->clash);
  free(c->todo);
  free(c);
  kx_convert_heap_end();
  return status;
}
