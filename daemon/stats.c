/* Counters and the stats reply. */
#include "stats.h"

#include <cjson/cJSON.h>
#include <malloc.h>

#include "kxp.h"

void kx_stats_init(kx_stats *s, uint64_t now_ns) {
  atomic_init(&s->requests, 0);
  atomic_init(&s->errors, 0);
  atomic_init(&s->bytes_in, 0);
  atomic_init(&s->bytes_out, 0);
  atomic_init(&s->files_written, 0);
  atomic_init(&s->connections, 0);
  atomic_init(&s->idle_timeouts, 0);
  atomic_init(&s->frame_timeouts, 0);
  atomic_init(&s->tls_failures, 0);
  atomic_init(&s->discarded, 0);
  s->start_ns = now_ns;
}

void kx_stats_heap(kx_stats_now *now) {
  struct mallinfo2 mi = mallinfo2();
  now->heap_in_use = mi.uordblks + mi.hblkhd;
  now->heap_free = mi.fordblks;
}

double kx_stats_uptime_s(const kx_stats *s, uint64_t now_ns) {
  return (double)(now_ns - s->start_ns) / 1e9;
}

static uint64_t get(const atomic_uint_fast64_t *c) {
  return atomic_load_explicit(c, memory_order_relaxed);
}

int kx_stats_reply(const kx_stats *s, const char *id, const kx_stats_now *now,
                   const char *prometheus, uint8_t **out, size_t *out_len) {
  /* doubles are exact for counts below 2^53, which counters never reach */
  const struct {
    const char *key;
    double value;
  } fields[] = {
      {"requests", (double)get(&s->requests)},
      {"errors", (double)get(&s->errors)},
      {"bytes_in", (double)get(&s->bytes_in)},
      {"bytes_out", (double)get(&s->bytes_out)},
      {"files_written", (double)get(&s->files_written)},
      {"queue_depth", (double)now->queue_depth},
      {"workers_busy", (double)now->workers_busy},
      {"connections", (double)atomic_load_explicit(&s->connections, memory_order_relaxed)},
      {"uptime_s", kx_stats_uptime_s(s, now->now_ns)},
      {"inflight_bytes", (double)now->inflight_bytes},
      {"inflight_limit", (double)now->inflight_limit},
      {"inflight_waiting", (double)now->inflight_waiting},
      {"idle_timeouts", (double)get(&s->idle_timeouts)},
      {"frame_timeouts", (double)get(&s->frame_timeouts)},
      {"discarded_bytes", (double)get(&s->discarded)},
      {"tls_handshake_failures", (double)get(&s->tls_failures)},
      {"heap_in_use_bytes", (double)now->heap_in_use},
      {"heap_free_bytes", (double)now->heap_free},
  };
  cJSON *o = kx_reply_begin(id, 1);
  for (size_t i = 0; o != NULL && i < sizeof fields / sizeof fields[0]; i++)
    if (cJSON_AddNumberToObject(o, fields[i].key, fields[i].value) == NULL) {
      cJSON_Delete(o);
      o = NULL;
    }
  if (o != NULL && prometheus != NULL &&
      cJSON_AddStringToObject(o, "prometheus", prometheus) == NULL) {
    cJSON_Delete(o);
    o = NULL;
  }
  return kx_reply_end(o, out, out_len);
}
