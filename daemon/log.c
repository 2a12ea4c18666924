/* See log.h. */
#include "log.h"

#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

/* Checked on every line rather than once into a global: a getenv and an fstat are cheap next
 * to the write, and the answer follows stderr if it is ever redirected. */
int kx_log_to_journal(void) {
  const char *js = getenv("JOURNAL_STREAM");
  uintmax_t dev, ino;
  struct stat st;
  if (js == NULL || sscanf(js, "%ju:%ju", &dev, &ino) != 2 || fstat(STDERR_FILENO, &st) < 0)
    return 0;
  return (uintmax_t)st.st_dev == dev && (uintmax_t)st.st_ino == ino;
}

/* The line is built first and written with one fwrite, so a reader of the pipe (journald,
 * a test) never sees half of it; a longer one is cut with "...". */
void kx_vlogp(kx_log_level level, const char *fmt, va_list ap) {
  char line[2048];
  int n = kx_log_to_journal() ? snprintf(line, sizeof line, "<%d>", (int)level)
                              : snprintf(line, sizeof line, "kimodo-exportd: ");
  int m = vsnprintf(line + n, sizeof line - (size_t)n - 1, fmt, ap);
  size_t len = (size_t)n + (m < 0 ? 0 : (size_t)m);
  if (len > sizeof line - 2) {
    len = sizeof line - 2;
    memcpy(line + len - 3, "...", 3);
  }
  line[len++] = '\n';
  fwrite(line, 1, len, stderr); /* stdio locks the stream for the call */
}

void kx_logp(kx_log_level level, const char *fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  kx_vlogp(level, fmt, ap);
  va_end(ap);
}
