/* Counters and the stats reply. */
#include "stats.h"

#include <cjson/cJSON.h>

void kx_stats_init(kx_stats *s, uint64_t now_ns) {
  atomic_init(&s->requests, 0);
  atomic_init(&s->errors, 0);
  atomic_init(&s->bytes_in, 0);
  atomic_init(&s->bytes_out, 0);
  atomic_init(&s->files_written, 0);
  atomic_init(&s->connections, 0);
  s->start_ns = now_ns;
}

double kx_stats_uptime_s(const kx_stats *s, uint64_t now_ns) {
  return (double)(now_ns - s->start_ns) / 1e9;
}

static uint64_t get(const atomic_uint_fast64_t *c) {
  return atomic_load_explicit(c, memory_order_relaxed);
}

char *kx_stats_reply_json(const kx_stats *s, const char *id, uint64_t queue_depth,
                          uint64_t workers_busy, uint64_t now_ns) {
  cJSON *o = cJSON_CreateObject();
  if (o == NULL)
    return NULL;
  if (id != NULL)
    cJSON_AddStringToObject(o, "id", id);
  cJSON_AddBoolToObject(o, "ok", 1);
  /* doubles are exact for counts below 2^53, which counters never reach */
  cJSON_AddNumberToObject(o, "requests", (double)get(&s->requests));
  cJSON_AddNumberToObject(o, "errors", (double)get(&s->errors));
  cJSON_AddNumberToObject(o, "bytes_in", (double)get(&s->bytes_in));
  cJSON_AddNumberToObject(o, "bytes_out", (double)get(&s->bytes_out));
  cJSON_AddNumberToObject(o, "files_written", (double)get(&s->files_written));
  cJSON_AddNumberToObject(o, "queue_depth", (double)queue_depth);
  cJSON_AddNumberToObject(o, "workers_busy", (double)workers_busy);
  cJSON_AddNumberToObject(o, "connections",
                          (double)atomic_load_explicit(&s->connections, memory_order_relaxed));
  cJSON_AddNumberToObject(o, "uptime_s", kx_stats_uptime_s(s, now_ns));
  char *txt = cJSON_PrintUnformatted(o);
  cJSON_Delete(o);
  return txt;
}
