/* Clocks, quantiles and /proc readings for the benchmark. */
#include "bench_util.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

int64_t kxb_now_ns(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

double kxb_now_s(void) { return (double)kxb_now_ns() * 1e-9; }

int64_t kxb_thread_cpu_ns(void) {
  struct timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

static int cmp_double(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

double kxb_quantile(double *v, size_t n, double q) {
  qsort(v, n, sizeof *v, cmp_double);
  /* nearest rank: the smallest value with at least q·n values at or below it */
  size_t k = (size_t)(q * (double)n + 0.999999);
  if (k < 1)
    k = 1;
  if (k > n)
    k = n;
  return v[k - 1];
}

double kxb_proc_cpu_s(int pid) {
  char path[64], buf[2048];
  snprintf(path, sizeof path, "/proc/%d/stat", pid);
  FILE *f = fopen(path, "r");
  if (f == NULL)
    return -1;
  size_t n = fread(buf, 1, sizeof buf - 1, f);
  fclose(f);
  buf[n] = '\0';
  /* the command name may hold spaces and parentheses: fields start after the last ')' */
  char *p = strrchr(buf, ')');
  if (p == NULL)
    return -1;
  p += 2; /* field 3, state */
  unsigned long long ut = 0, st = 0;
  /* fields 3..13 skipped, 14 utime, 15 stime */
  if (sscanf(p, "%*c %*d %*d %*d %*d %*d %*u %*u %*u %*u %*u %llu %llu", &ut, &st) != 2)
    return -1;
  return (double)(ut + st) / (double)sysconf(_SC_CLK_TCK);
}

int kxb_proc_mem_kib(int pid, long *rss_kib, long *hwm_kib) {
  char path[64], line[256];
  snprintf(path, sizeof path, "/proc/%d/status", pid);
  FILE *f = fopen(path, "r");
  if (f == NULL)
    return -1;
  *rss_kib = *hwm_kib = -1;
  while (fgets(line, sizeof line, f)) {
    if (strncmp(line, "VmRSS:", 6) == 0)
      *rss_kib = strtol(line + 6, NULL, 10);
    if (strncmp(line, "VmHWM:", 6) == 0)
      *hwm_kib = strtol(line + 6, NULL, 10);
  }
  fclose(f);
  return (*rss_kib < 0 || *hwm_kib < 0) ? -1 : 0;
}
