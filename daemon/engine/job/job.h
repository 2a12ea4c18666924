/* One export's life: name and check every output in the formats given (their table rows), build and write each
 * sample in each format into the store, commit all or nothing. No sockets, no JSON: the
 * daemon's worker pool, the CLI and the tests call it alike. */
#ifndef KX_JOB_H
#define KX_JOB_H

#include <stdint.h>

#include "export/formats.h"
#include "motion/motion.h"
#include "export/options.h"
#include "store/store.h"

/* Builds sample s (0 <= s < samples) into *out; returns 0, or -1 with *err set. */
typedef int (*kx_job_sample_fn)(void *ctx, int s, kx_motion *out, kx_error *err);

/* Runs task(arg, i) for every i in [0, n), some of them at once on other threads when there
 * are idle ones, and returns when every call has returned. */
typedef struct kx_job_fanout {
  void (*run)(void *ctx, int n, void (*task)(void *arg, int i), void *arg);
  void *ctx;
  /* optional: 0 when a task waiting for another's short step should sleep at once rather
   * than spin (other work waits for a CPU) */
  int (*spin_ok)(void *ctx);
} kx_job_fanout;

/* As kx_job_sample_fn, with par to run parts of the build at once on other threads. */
typedef int (*kx_job_sample_on_fn)(void *ctx, int s, const kx_job_fanout *par, kx_motion *out,
                                   kx_error *err);

typedef struct kx_job {
  kx_skel_id skeleton; /* the input skeleton; every format must support it */
  const char *output;  /* the stem (naming.h) */
  int overwrite;
  /* 1..KX_MAX_FORMATS distinct rows in table order, as kx_formats_resolve gives them */
  int n_formats;
  const kx_format_desc *const *formats;
  const kx_option_set *options; /* NULL: every option at its default */
  int samples;                  /* B >= 1 */
  kx_job_sample_fn sample;
  /* optional: used instead of sample under a fanout, par then being the threads that wait
   * for the motion (the same motion, the same bits) */
  kx_job_sample_on_fn sample_on;
  void *ctx;
  /* NULL: one file after another. Else a sample's formats are written at once (when the
   * store allows it), the sample built once before them; samples stay one at a time. */
  const kx_job_fanout *fanout;
} kx_job;

typedef struct kx_job_result {
  int n_paths;
  char **paths;     /* relative to the store, sample by sample, formats in table order */
  uint64_t bytes;   /* bytes written over all files */
  uint32_t samples; /* samples written */
  uint32_t frames;  /* frames of the first sample */
  /* When kx_job_run fails with KX_E_EXISTS (the rest is then empty): how many targets
   * exist. The message names them and no way out: each front end words its own (the
   * request's overwrite on the wire, --overwrite in the CLI). */
  int n_existing;
} kx_job_result;

/* An upper bound of the bytes kx_job_run holds besides the samples' motions: the paths of
 * samples x n_fmts files of a stem of stem_len bytes, the store's entries for them, and the
 * formats' working buffers for T frames, all of them at once (a fanout writes a sample's
 * formats together). */
uint64_t kx_job_working_bytes(const kx_format_desc *const *fmts, int n_fmts, uint64_t samples,
                              uint64_t stem_len, uint64_t T);

/* Runs the job. Returns 0 with *res filled (free with kx_job_result_free) or -1 with *err
 * set; on error the store is left as it was (the store's promise, store.h). */
int kx_job_run(kx_store *store, const kx_job *job, kx_job_result *res, kx_error *err);
void kx_job_result_free(kx_job_result *res);

#endif
