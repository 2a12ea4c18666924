/* Counting and the text exposition format; see metrics.h. */
#include "metrics.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "export/formats.h"
#include "kxp.h"

/* upper bounds in seconds; an export of a few frames takes milliseconds, a large batch
 * seconds */
static const double bucket_le[KX_N_BUCKETS] = {0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1,
                                               0.25,   0.5,   1,      2.5,   5,    10,    30};
static const char *const op_names[KX_MOP_COUNT] = {"export", "ping", "stats", "other"};

void kx_metrics_init(kx_metrics *m) {
  memset(m, 0, sizeof *m);
  struct timespec now;
  clock_gettime(CLOCK_REALTIME, &now);
  m->start_time_s = (double)now.tv_sec + (double)now.tv_nsec / 1e9;
}

const char *kx_metrics_result_name(int r) {
  return r == KX_RESULT_DROPPED ? "dropped" : r == KX_OK ? "ok" : kx_code_name((kx_code)r);
}

const char *kx_metrics_op_name(int op) {
  return op_names[op >= 0 && op < KX_MOP_COUNT ? op : KX_MOP_OTHER];
}

void kx_metrics_request(kx_metrics *m, int op, int result, const kx_format_desc *const *fmts,
                        int n_fmts, double seconds) {
  if (op < 0 || op >= KX_MOP_COUNT)
    op = KX_MOP_OTHER;
  if (result < 0 || result >= KX_N_RESULTS)
    result = KX_E_INTERNAL;
  m->requests[op][result]++;
  for (int i = 0; i < n_fmts; i++)
    for (int f = 0; f < kx_format_count() && f < KX_METRICS_FORMATS; f++)
      if (kx_format_at(f) == fmts[i])
        m->formats[f][result]++;
  for (int b = 0; b < KX_N_BUCKETS; b++)
    if (seconds <= bucket_le[b])
      m->buckets[op][b]++;
  m->count[op]++;
  m->sum_s[op] += seconds;
}

/* ---- the text ------------------------------------------------------------ */

typedef struct text {
  char *buf;
  size_t len, cap;
  int oom;
} text;

__attribute__((format(printf, 2, 3))) static void put(text *t, const char *fmt, ...) {
  for (;;) {
    if (t->oom)
      return;
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(t->buf + t->len, t->cap - t->len, fmt, ap);
    va_end(ap);
    if (n < 0) {
      t->oom = 1;
      return;
    }
    if ((size_t)n < t->cap - t->len) {
      t->len += (size_t)n;
      return;
    }
    size_t cap = (t->cap + (size_t)n) * 2;
    char *p = realloc(t->buf, cap);
    if (p == NULL) {
      t->oom = 1;
      return;
    }
    t->buf = p;
    t->cap = cap;
  }
}

static void family(text *t, const char *name, const char *type, const char *help) {
  put(t, "# HELP kimodo_exportd_%s %s\n# TYPE kimodo_exportd_%s %s\n", name, help, name, type);
}

static void one(text *t, const char *name, const char *type, const char *help, double v) {
  family(t, name, type, help);
  put(t, "kimodo_exportd_%s %.17g\n", name, v);
}

static uint64_t get(const atomic_uint_fast64_t *c) {
  return atomic_load_explicit(c, memory_order_relaxed);
}

char *kx_metrics_text(const kx_metrics *m, const kx_stats *st, const kx_stats_now *now) {
  text t = {.buf = malloc(8192), .cap = 8192};
  if (t.buf == NULL)
    return NULL;
  t.buf[0] = '\0';
  family(&t, "build_info", "gauge", "The daemon's version (always 1).");
  put(&t, "kimodo_exportd_build_info{version=\"%s\"} 1\n", KXP_VERSION);
  one(&t, "start_time_seconds", "gauge", "When the daemon started, seconds since the epoch.",
      m->start_time_s);

  family(&t, "requests_total", "counter",
         "Requests answered (or dropped with their connection), by op and result: ok, an "
         "error code, or dropped.");
  for (int op = 0; op < KX_MOP_COUNT; op++)
    for (int r = 0; r < KX_N_RESULTS; r++)
      if (m->requests[op][r] > 0 || (r == KX_OK && op != KX_MOP_OTHER))
        put(&t, "kimodo_exportd_requests_total{op=\"%s\",result=\"%s\"} %llu\n", op_names[op],
            kx_metrics_result_name(r), (unsigned long long)m->requests[op][r]);
  family(&t, "export_formats_total", "counter",
         "Exports by format asked for (or written by default) and result; an export of "
         "several formats counts once in each.");
  for (int f = 0; f < kx_format_count() && f < KX_METRICS_FORMATS; f++)
    for (int r = 0; r < KX_N_RESULTS; r++)
      if (m->formats[f][r] > 0 || r == KX_OK)
        put(&t, "kimodo_exportd_export_formats_total{format=\"%s\",result=\"%s\"} %llu\n",
            kx_format_at(f)->name, kx_metrics_result_name(r), (unsigned long long)m->formats[f][r]);
  family(&t, "request_duration_seconds", "histogram",
         "Time from a request's header to its reply, by op.");
  for (int op = 0; op < KX_MOP_COUNT; op++) {
    for (int b = 0; b < KX_N_BUCKETS; b++)
      put(&t, "kimodo_exportd_request_duration_seconds_bucket{op=\"%s\",le=\"%g\"} %llu\n",
          op_names[op], bucket_le[b], (unsigned long long)m->buckets[op][b]);
    put(&t, "kimodo_exportd_request_duration_seconds_bucket{op=\"%s\",le=\"+Inf\"} %llu\n",
        op_names[op], (unsigned long long)m->count[op]);
    put(&t, "kimodo_exportd_request_duration_seconds_sum{op=\"%s\"} %.9g\n", op_names[op],
        m->sum_s[op]);
    put(&t, "kimodo_exportd_request_duration_seconds_count{op=\"%s\"} %llu\n", op_names[op],
        (unsigned long long)m->count[op]);
  }
  one(&t, "received_bytes_total", "counter", "Bytes read from clients' sockets.",
      (double)get(&st->bytes_in));
  one(&t, "sent_bytes_total", "counter", "Bytes of replies written to clients' sockets.",
      (double)get(&st->bytes_out));
  one(&t, "discarded_bytes_total", "counter",
      "Payload bytes read and dropped (refused requests, unused tails).",
      (double)get(&st->discarded));
  one(&t, "files_written_total", "counter", "Files committed below the output root.",
      (double)get(&st->files_written));
  one(&t, "idle_timeouts_total", "counter", "Connections closed by --idle-timeout.",
      (double)get(&st->idle_timeouts));
  one(&t, "frame_timeouts_total", "counter", "Connections closed by --frame-timeout.",
      (double)get(&st->frame_timeouts));
  one(&t, "tls_handshake_failures_total", "counter",
      "TLS handshakes refused or broken off (bad or missing certificates, plaintext clients).",
      (double)get(&st->tls_failures));
  one(&t, "connections_opened_total", "counter", "Connections accepted.",
      (double)m->connections_opened);
  one(&t, "connections", "gauge", "Open connections served.",
      (double)atomic_load_explicit(&st->connections, memory_order_relaxed));
  one(&t, "inflight_requests", "gauge",
      "Requests received and not yet answered (receiving, waiting, queued or running).",
      (double)m->inflight_requests);
  one(&t, "inflight_bytes", "gauge",
      "Bytes the --max-inflight budget holds: payloads and working sets.",
      (double)now->inflight_bytes);
  one(&t, "inflight_limit_bytes", "gauge", "The --max-inflight budget.",
      (double)now->inflight_limit);
  one(&t, "inflight_waiting_connections", "gauge", "Connections paused until the budget has room.",
      (double)now->inflight_waiting);
  one(&t, "queue_depth", "gauge", "Exports waiting for a worker.", (double)now->queue_depth);
  one(&t, "workers_busy", "gauge", "Workers exporting now.", (double)now->workers_busy);
  one(&t, "heap_in_use_bytes", "gauge", "Bytes malloc'd and not yet freed, in every arena.",
      (double)now->heap_in_use);
  one(&t, "heap_free_bytes", "gauge", "Freed bytes the allocator keeps for reuse (not unmapped).",
      (double)now->heap_free);
  if (t.oom) {
    free(t.buf);
    return NULL;
  }
  return t.buf;
}
