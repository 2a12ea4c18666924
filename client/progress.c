/* Progress line and summary (progress.h). */
#include "progress.h"

#include "common/escape.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

int kx_progress_start(kx_progress *p, const char *verb, int total) {
  memset(p, 0, sizeof *p);
  p->verb = verb;
  p->total = total;
  p->tty = isatty(2);
  p->errors = calloc((size_t)total + 1, sizeof *p->errors);
  clock_gettime(CLOCK_MONOTONIC, &p->start);
  return p->errors ? 0 : -1;
}

double kx_progress_seconds(const kx_progress *p) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)(t.tv_sec - p->start.tv_sec) + (double)(t.tv_nsec - p->start.tv_nsec) / 1e9;
}

void kx_progress_file(kx_progress *p, int i, const char *error) {
  p->done++;
  if (error) {
    p->failed++;
    if (i >= 0 && i < p->total && !p->errors[i])
      p->errors[i] = strdup(error); /* NULL on out of memory: still counted */
  }
  if (!p->tty)
    return;
  double t = kx_progress_seconds(p), rate = t > 0 ? p->done / t : 0;
  fprintf(stderr, "\r%d/%d  %.1f files/s  ETA %.0f s  ", p->done, p->total, rate,
          rate > 0 ? (p->total - p->done) / rate : 0.0);
}

int kx_progress_finish(kx_progress *p) {
  if (p->tty && p->total)
    fputc('\n', stderr);
  const int ok = p->done - p->failed, skipped = p->total - p->done;
  fprintf(stderr, "%s %d, skipped %d, failed %d, %.2f s\n", p->verb, ok, skipped, p->failed,
          kx_progress_seconds(p));
  for (int i = 0; i < p->total; i++)
    if (p->errors[i]) {
      char shown[2048]; /* a file name with a newline or an escape stays on its line */
      kx_escape_controls(p->errors[i], shown, sizeof shown);
      fprintf(stderr, "failed: %s\n", shown);
    }
  for (int i = 0; i < p->total; i++) free(p->errors[i]);
  free(p->errors);
  p->errors = NULL;
  return p->failed || skipped ? 2 : 0;
}
