/* Daemon counters: updated from the loop thread and the workers (C11 atomics), read for
 * the `stats` reply. */
#ifndef KX_STATS_H
#define KX_STATS_H

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

typedef struct kx_stats {
  atomic_uint_fast64_t requests;       /* complete frames received */
  atomic_uint_fast64_t errors;         /* error replies sent */
  atomic_uint_fast64_t bytes_in;       /* socket bytes read */
  atomic_uint_fast64_t bytes_out;      /* socket bytes written */
  atomic_uint_fast64_t files_written;  /* files committed */
  atomic_int connections;              /* open connections */
  atomic_uint_fast64_t idle_timeouts;  /* connections closed by --idle-timeout */
  atomic_uint_fast64_t frame_timeouts; /* connections closed by --frame-timeout */
  atomic_uint_fast64_t discarded;      /* payload bytes of refused requests, read and dropped */
  atomic_uint_fast64_t tls_failures;   /* TLS handshakes that failed (tls.c) */
  uint64_t start_ns;                   /* uv_hrtime() at start */
} kx_stats;

/* Values the loop reads at the time of a `stats` request. */
typedef struct kx_stats_now {
  uint64_t now_ns;
  uint64_t queue_depth; /* exports waiting for a worker */
  uint64_t workers_busy;
  uint64_t inflight_bytes;   /* payload bytes held: being received, queued or running */
  uint64_t inflight_limit;   /* --max-inflight */
  uint64_t inflight_waiting; /* connections paused until the budget has room */
  uint64_t heap_in_use;      /* malloc'd bytes not yet freed (0: the allocator does not say) */
  uint64_t heap_free;        /* freed bytes the allocator keeps for reuse */
} kx_stats_now;

void kx_stats_init(kx_stats *s, uint64_t now_ns);
/* The heap figures of *now from glibc's mallinfo2 (every arena; it takes each arena's lock).
 * A sanitizer's allocator reports zeros. */
void kx_stats_heap(kx_stats_now *now);
static inline void kx_stats_add(atomic_uint_fast64_t *c, uint64_t n) {
  atomic_fetch_add_explicit(c, n, memory_order_relaxed);
}
double kx_stats_uptime_s(const kx_stats *s, uint64_t now_ns);

/* The `stats` reply, {"id"?, "ok": true, counters..., "prometheus"?}, as a malloc'd frame;
 * prometheus (NULL: left out) is the metrics text asked for with "prometheus": true.
 * Returns 0, or -1 (out of memory) with *out NULL. */
int kx_stats_reply(const kx_stats *s, const char *id, const kx_stats_now *now,
                   const char *prometheus, uint8_t **out, size_t *out_len);

#endif
