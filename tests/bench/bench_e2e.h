/* The daemon end to end (parts 3 and 4 of the benchmark table): C client threads, one
 * kx_client each, pushing one clip over the Unix socket, TCP or TLS. */
#ifndef KX_BENCH_E2E_H
#define KX_BENCH_E2E_H

#include <stdio.h>

#include "bench_clips.h"

typedef struct kxb_e2e_cfg {
  const char *label;     /* echoed in the JSON line */
  const char *unix_path; /* one of unix_path / tcp */
  const char *tcp;       /* "HOST:PORT" */
  const char *tls_ca;    /* with tcp: TLS, trusting this CA file (the name checked: localhost) */
  int clients;
  int depth;     /* requests in flight per client (pipelining), >= 1 */
  long requests; /* total over all clients; 0: run for `seconds` */
  double seconds;
  double rate;   /* total requests/s, paced per client (depth 1); 0: closed loop */
  int pid;       /* the daemon, for CPU and memory readings; 0: none */
  int mem_marks; /* read VmRSS/VmHWM after warm-up, at 1%, 50%, 99.5% of
                              `requests` and once all replies are in */
  int ring;      /* output stems per client, reused with overwrite (> depth) */
  int warmup;    /* requests per client before the clock starts */
  const kxb_clip *clip;
  const char *const *formats;
  int n_formats;
} kxb_e2e_cfg;

/* Runs one configuration and prints one JSON line: requests/s, latency p50/p90/p99/max (ms),
 * daemon CPU s per request, errors, and the memory readings when asked. */
int kxb_run_e2e(const kxb_e2e_cfg *cfg, FILE *out, kx_error *err);

#endif
