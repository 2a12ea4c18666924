/* The daemon's Prometheus metrics: counts kept per request (by op and result, by format,
 * a duration histogram), connections, and the text exposition format that GET /metrics
 * (metrics_http.c) and `stats` with "prometheus": true both serve. Everything here runs on
 * the loop thread; the counters the workers also move are kx_stats' atomics. */
#ifndef KX_METRICS_H
#define KX_METRICS_H

#include <stddef.h>
#include <stdint.h>

#include "common/kx_error.h"
#include "stats.h"

enum { KX_MOP_EXPORT, KX_MOP_PING, KX_MOP_STATS, KX_MOP_OTHER, KX_MOP_COUNT };
/* result index: a kx_code (KX_OK is "ok"), or KX_RESULT_DROPPED: the connection closed
 * before the reply */
#define KX_RESULT_DROPPED KX_CODE_COUNT
#define KX_N_RESULTS (KX_CODE_COUNT + 1)
#define KX_METRICS_FORMATS 8 /* rows of the format table counted */
#define KX_N_BUCKETS 15

typedef struct kx_metrics {
  uint64_t requests[KX_MOP_COUNT][KX_N_RESULTS];
  uint64_t formats[KX_METRICS_FORMATS][KX_N_RESULTS]; /* by row of the format table */
  uint64_t buckets[KX_MOP_COUNT][KX_N_BUCKETS];       /* cumulative, as exposed */
  uint64_t count[KX_MOP_COUNT];
  double sum_s[KX_MOP_COUNT];
  uint64_t connections_opened;
  int64_t inflight_requests; /* requests received and not yet answered */
  double start_time_s;       /* wall clock at start, seconds since the epoch */
} kx_metrics;

void kx_metrics_init(kx_metrics *m);
/* The names requests are counted and logged under: "export", ...; "ok", a code, "dropped". */
const char *kx_metrics_op_name(int op);
const char *kx_metrics_result_name(int result);
/* One request ended: op (KX_MOP_*), result, the formats it wrote or asked for (NULL, 0
 * when none are known) and its duration. */
struct kx_format_desc;
void kx_metrics_request(kx_metrics *m, int op, int result, const struct kx_format_desc *const *fmts,
                        int n_fmts, double seconds);

/* The exposition text (version 0.0.4) as a malloc'd NUL-terminated string, NULL when out
 * of memory. */
char *kx_metrics_text(const kx_metrics *m, const kx_stats *st, const kx_stats_now *now);

#endif
