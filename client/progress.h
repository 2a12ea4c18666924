/* Progress and summary of the many-file commands (convert, push --each): on a terminal a
 * line done/total, files/s, ETA; at the end one summary line and one line per failure. */
#ifndef KX_PROGRESS_H
#define KX_PROGRESS_H

#include <time.h>

typedef struct kx_progress {
  const char *verb; /* "converted", "pushed" */
  int total, done, failed;
  int tty;
  char **errors; /* per file, NULL when fine */
  struct timespec start;
} kx_progress;

int kx_progress_start(kx_progress *p, const char *verb, int total); /* -1: out of memory */
double kx_progress_seconds(const kx_progress *p);
/* File i finished (error NULL when it succeeded); redraws the line on a terminal. */
void kx_progress_file(kx_progress *p, int i, const char *error);
/* Prints the summary and the failures; the exit status: 0 all done, 2 a failure or a file
 * left undone. Frees what start allocated. */
int kx_progress_finish(kx_progress *p);

#endif
