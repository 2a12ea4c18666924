/* The daemon's log: one line on stderr per call, prefixed with the program name. stderr is
 * locked for the whole line, so lines from different threads never interleave. */
#ifndef KX_LOG_H
#define KX_LOG_H

#include <stdarg.h>
#include <stdio.h>

static inline void kx_log(const char *fmt, ...) __attribute__((format(printf, 1, 2)));

static inline void kx_log(const char *fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  flockfile(stderr);
  fputs("kimodo-exportd: ", stderr);
  vfprintf(stderr, fmt, ap);
  fputc('\n', stderr);
  funlockfile(stderr);
  va_end(ap);
}

#endif
