/* Small helpers shared by the benchmark's parts: clocks, medians and percentiles, /proc
 * readings of another process. */
#ifndef KX_BENCH_UTIL_H
#define KX_BENCH_UTIL_H

#include <stddef.h>
#include <stdint.h>

/* CLOCK_MONOTONIC in nanoseconds / seconds. */
int64_t kxb_now_ns(void);
double kxb_now_s(void);
/* CLOCK_THREAD_CPUTIME_ID in nanoseconds: the calling thread's CPU time, which other work
 * on a shared machine does not stretch as it does the wall clock (cache and frequency
 * effects aside). */
int64_t kxb_thread_cpu_ns(void);

/* Sorts v in place; the q-quantile (0..1) by nearest rank. n > 0. */
double kxb_quantile(double *v, size_t n, double q);
static inline double kxb_median(double *v, size_t n) { return kxb_quantile(v, n, 0.5); }

/* utime + stime of process pid in seconds (all its threads), from /proc/PID/stat;
 * -1 when it cannot be read. */
double kxb_proc_cpu_s(int pid);
/* VmRSS and VmHWM of pid in KiB from /proc/PID/status; -1 when unreadable. */
int kxb_proc_mem_kib(int pid, long *rss_kib, long *hwm_kib);

#endif
