/* kx_bench: the benchmark program behind tests/bench/run.py (which prints the table).
 *
 *   kx_bench export --data DIR --out DIR [--reps N] [--only LABEL] [--clip NAME]
 *   kx_bench e2e --data DIR (--unix PATH | --tcp HOST:PORT [--tls-ca FILE]) --clients N
 *                [--requests R | --seconds S] [--depth D] [--rate R] [--pid PID]
 *                [--mem-marks] [--label L] [--clip soma150] [--formats npz,bvh]
 *
 * Prints JSON lines. Clips: soma150 and soma300 (Kimodo SOMA examples, 30 joints),
 * soma77_150 (soma150 on 77 joints with every joint moving), g1_150 (Kimodo G1), smplx150
 * (synthetic SMPL-X); e2e also soma30 (soma-01's first 30 frames, for long memory runs). */
#include <getopt.h>
#include <malloc.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bench_clips.h"
#include "bench_e2e.h"
#include "bench_export.h"

/* The export rows run on a thread of their own, as exports do on the daemon's workers (glibc
 * gives such a thread its own malloc arena), under the malloc thresholds main() fixes as
 * daemon/main.c does. */
typedef struct export_job {
  const kxb_clip *clips;
  int n;
  const char *out_dir, *only;
  int reps, rc;
  kx_error err;
} export_job;

static void *export_main(void *arg) {
  export_job *j = arg;
  j->rc = kxb_run_export(j->clips, j->n, j->out_dir, j->reps, j->only, stdout, &j->err);
  return NULL;
}

enum { CLIP_SOMA150, CLIP_SOMA300, CLIP_SOMA77_150, CLIP_G1_150, CLIP_SMPLX150, CLIP_COUNT };
enum { CLIP_SOMA30 = CLIP_COUNT, CLIP_ALL }; /* e2e only: soma-01 cut to 30 frames */

/* The real clips: soma-01 has 150 frames and soma-05 300, g1-01 150 (cut/tiled otherwise). */
static int load_clips(const char *data, kxb_clip *clips, kx_error *err) {
  if (kxb_clip_from_example(data, "soma-01_single_text_prompt", "soma150", "somaskel30", 150,
                            &clips[CLIP_SOMA150], err) < 0 ||
      kxb_clip_from_example(data, "soma-05_root_path", "soma300", "somaskel30", 300,
                            &clips[CLIP_SOMA300], err) < 0 ||
      kxb_clip_soma77_moving(&clips[CLIP_SOMA150], "soma77_150", &clips[CLIP_SOMA77_150], err) <
          0 ||
      kxb_clip_from_example(data, "g1-01_single_text_prompt", "g1_150", "g1skel34", 150,
                            &clips[CLIP_G1_150], err) < 0 ||
      kxb_clip_smplx("smplx150", 150, &clips[CLIP_SMPLX150], err) < 0 ||
      kxb_clip_from_example(data, "soma-01_single_text_prompt", "soma30", "somaskel30", 30,
                            &clips[CLIP_SOMA30], err) < 0)
    return -1;
  return 0;
}

static void usage(void) {
  fprintf(stderr,
          "usage: kx_bench export --data DIR --out DIR [--reps N] [--only LABEL] [--clip NAME]\n"
          "       kx_bench e2e --data DIR (--unix PATH | --tcp HOST:PORT [--tls-ca FILE])\n"
          "                --clients N\n"
          "                [--requests R | --seconds S] [--depth D] [--rate R] [--pid PID]\n"
          "                [--mem-marks] [--label L] [--clip NAME] [--formats a,b]\n");
}

/* The command line after the mode. */
typedef struct bench_opts {
  const char *data, *out_dir, *only, *clip_name;
  char formats[128];
  kxb_e2e_cfg e;
  int reps, clip_given;
} bench_opts;

/* Returns 0, or -1 on an unknown option (usage printed). */
static int parse_opts(int argc, char **argv, bench_opts *o) {
  static const struct option opts[] = {{"data", required_argument, NULL, 'd'},
                                       {"out", required_argument, NULL, 'o'},
                                       {"reps", required_argument, NULL, 'r'},
                                       {"only", required_argument, NULL, 'O'},
                                       {"unix", required_argument, NULL, 'u'},
                                       {"tcp", required_argument, NULL, 't'},
                                       {"clients", required_argument, NULL, 'c'},
                                       {"requests", required_argument, NULL, 'n'},
                                       {"seconds", required_argument, NULL, 's'},
                                       {"depth", required_argument, NULL, 'D'},
                                       {"rate", required_argument, NULL, 'R'},
                                       {"pid", required_argument, NULL, 'p'},
                                       {"mem-marks", no_argument, NULL, 'm'},
                                       {"label", required_argument, NULL, 'l'},
                                       {"clip", required_argument, NULL, 'C'},
                                       {"formats", required_argument, NULL, 'f'},
                                       {"warmup", required_argument, NULL, 'w'},
                                       {"tls-ca", required_argument, NULL, 'T'},
                                       {NULL, 0, NULL, 0}};
  optind = 2;
  int ch;
  while ((ch = getopt_long(argc, argv, "", opts, NULL)) != -1) {
    switch (ch) {
    case 'd':
      o->data = optarg;
      break;
    case 'o':
      o->out_dir = optarg;
      break;
    case 'r':
      o->reps = atoi(optarg);
      break;
    case 'O':
      o->only = optarg;
      break;
    case 'u':
      o->e.unix_path = optarg;
      break;
    case 't':
      o->e.tcp = optarg;
      break;
    case 'c':
      o->e.clients = atoi(optarg);
      break;
    case 'n':
      o->e.requests = atol(optarg);
      break;
    case 's':
      o->e.seconds = atof(optarg);
      break;
    case 'D':
      o->e.depth = atoi(optarg);
      break;
    case 'R':
      o->e.rate = atof(optarg);
      break;
    case 'p':
      o->e.pid = atoi(optarg);
      break;
    case 'm':
      o->e.mem_marks = 1;
      break;
    case 'l':
      o->e.label = optarg;
      break;
    case 'C':
      o->clip_name = optarg;
      o->clip_given = 1;
      break;
    case 'f':
      snprintf(o->formats, sizeof o->formats, "%s", optarg);
      break;
    case 'w':
      o->e.warmup = atoi(optarg);
      break;
    case 'T':
      o->e.tls_ca = optarg;
      break;
    default:
      usage();
      return -1;
    }
  }
  return 0;
}

/* kx_bench export: the rows on a thread of their own. Returns the exit code. */
static int run_export(const bench_opts *o, const kxb_clip *clips) {
  if (o->out_dir == NULL || o->reps < 1) {
    usage();
    return 2;
  }
  export_job j = {
      .clips = clips, .n = CLIP_COUNT, .out_dir = o->out_dir, .only = o->only, .reps = o->reps};
  for (int i = 0; o->clip_given && i < CLIP_COUNT; i++)
    if (strcmp(clips[i].name, o->clip_name) == 0)
      j.clips = &clips[i], j.n = 1;
  pthread_t th;
  if (pthread_create(&th, NULL, export_main, &j) != 0 || pthread_join(th, NULL) != 0) {
    fprintf(stderr, "kx_bench export: cannot start a thread\n");
    return 1;
  }
  if (j.rc < 0) {
    fprintf(stderr, "kx_bench export: %s\n", j.err.message);
    return 1;
  }
  return 0;
}

/* kx_bench e2e. Returns the exit code. */
static int run_e2e(bench_opts *o, const kxb_clip *clips) {
  kxb_e2e_cfg *e = &o->e;
  const char *fmts[8];
  int nf = 0;
  for (char *tok = strtok(o->formats, ","); tok && nf < 8; tok = strtok(NULL, ","))
    fmts[nf++] = tok;
  e->formats = fmts;
  if (e->ring <= e->depth)
    e->ring = e->depth + 1; /* no two requests in flight on one stem */
  e->n_formats = nf;
  for (int i = 0; i < CLIP_ALL; i++)
    if (strcmp(clips[i].name, o->clip_name) == 0)
      e->clip = &clips[i];
  if (e->clip == NULL || (!e->unix_path == !e->tcp) || e->clients < 1 || e->depth < 1 ||
      (e->requests <= 0 && e->seconds <= 0)) {
    usage();
    return 2;
  }
  kx_error err = {0};
  if (kxb_run_e2e(e, stdout, &err) < 0) {
    fprintf(stderr, "kx_bench e2e: %s\n", err.message);
    return 1;
  }
  return 0;
}

int main(int argc, char **argv) {
  /* The same as daemon/main.c at start, so every row measures what the daemon runs: freed
   * per-request arrays stay in the heap instead of being unmapped and faulted in again. */
  mallopt(M_MMAP_THRESHOLD, 4 << 20);
  mallopt(M_TRIM_THRESHOLD, 64 << 20);
  if (argc < 2) {
    usage();
    return 2;
  }
  const char *mode = argv[1];
  static bench_opts o = {.clip_name = "soma150",
                         .formats = "npz,bvh",
                         .e = {.label = "run", .clients = 1, .depth = 1, .ring = 4, .warmup = 2},
                         .reps = 21};
  o.data = getenv("KX_TEST_DATA") ? getenv("KX_TEST_DATA") : "tests/data";
  if (parse_opts(argc, argv, &o) < 0)
    return 2;
  kxb_clip clips[CLIP_ALL];
  memset(clips, 0, sizeof clips);
  kx_error err = {0};
  if (load_clips(o.data, clips, &err) < 0) {
    fprintf(stderr, "kx_bench: %s\n", err.message);
    return 1;
  }
  int rc;
  if (strcmp(mode, "export") == 0) {
    rc = run_export(&o, clips);
  } else if (strcmp(mode, "e2e") == 0) {
    rc = run_e2e(&o, clips);
  } else {
    usage();
    rc = 2;
  }
  for (int i = 0; i < CLIP_ALL; i++) kxb_clip_free(&clips[i]);
  return rc;
}
