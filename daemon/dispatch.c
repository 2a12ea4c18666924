/* Requests of one connection; see dispatch.h. An export's payload is allocated only once
 * its header has passed every check (token and --max-elements included) and the
 * daemon-wide --max-inflight budget has room for its whole memory account (payload and
 * working set, kx_request_footprint), which it holds until its reply. */
#include "dispatch.h"
#include "ping.h"

#include <cjson/cJSON.h>
#include <inttypes.h>
#include <stddef.h>
#include <stdlib.h>

#include "metrics.h"
#include "stats.h"
#include "token.h"

/* ---- the pool ------------------------------------------------------------ */

static void fanout_on_pool(void *pool, int n, void (*task)(void *arg, int i), void *arg) {
  kx_pool_fanout(pool, n, task, arg);
}

/* On a worker thread: the export itself, into the store (which never changes while the
 * server runs); a sample's formats are written at once on the workers that are idle. */
static void job_work(kx_pool_job *j) {
  kx_slot *s = (kx_slot *)((char *)j - offsetof(kx_slot, job));
  kx_store *store = s->conn->set->store;
  const kx_job_fanout fan = {
      .run = fanout_on_pool, .ctx = s->conn->set->pool, .spin_ok = kx_pool_spin_ok};
  kx_error_clear(&s->err);
  /* skipped when the connection closed before a worker got to it (grace over); an export
   * that has started is not interrupted */
  if (atomic_load(&s->cancelled))
    s->rc = kx_fail(&s->err, KX_E_SHUTTING_DOWN, "the connection closed before the export ran");
  else
    s->rc = kx_request_export(store, &s->req, s->frame.payload, &fan, &s->res, &s->err);
  kx_frame_free(&s->frame); /* free the payload here, not on the loop thread */
}

/* After the reply is queued: the old versions the export replaced are freed
 * (kx_store_defer_release, set by kx_root_open). */
static void release_replaced(void *store) { kx_store_release_replaced(store); }

static int export_reply(const kx_slot *s, uint8_t **out, size_t *out_len) {
  cJSON *o = kx_reply_begin(kx_slot_id(s), 1);
  cJSON *paths = o != NULL ? cJSON_AddArrayToObject(o, "paths") : NULL;
  int ok = paths != NULL;
  for (int i = 0; ok && i < s->res.n_paths; i++)
    ok = cJSON_AddItemToArray(paths, cJSON_CreateString(s->res.paths[i]));
  ok = ok && cJSON_AddNumberToObject(o, "samples", s->res.samples) != NULL &&
       cJSON_AddNumberToObject(o, "frames", s->res.frames) != NULL &&
       cJSON_AddNumberToObject(o, "elapsed_ms", (double)(uv_hrtime() - s->t0) / 1e6) != NULL;
  if (!ok) {
    cJSON_Delete(o);
    o = NULL;
  }
  return kx_reply_end(o, out, out_len);
}

static int ping_reply(const kx_slot *s, uint8_t **out, size_t *out_len) {
  cJSON *o = kx_reply_begin(kx_slot_id(s), 1);
  if (o != NULL && (cJSON_AddStringToObject(o, "version", KXP_VERSION) == NULL ||
                    (s->req.describe &&
                     kx_ping_describe(o, s->conn->dec.max_header, s->conn->dec.max_payload) < 0))) {
    cJSON_Delete(o);
    o = NULL;
  }
  return kx_reply_end(o, out, out_len);
}

/* Back on the loop thread: the export's reply takes its place in the order. */
static void job_done(kx_pool_job *j) {
  kx_slot *s = (kx_slot *)((char *)j - offsetof(kx_slot, job));
  kx_conn *c = s->conn;
  c->refs++;          /* the budget's wake-ups below may run other connections' code */
  kx_slot_release(s); /* job_work freed the payload */
  s->ran = 1;
  if (s->rc == 0)
    kx_stats_add(&c->set->stats->files_written, (uint64_t)s->res.n_paths);
  if (c->closing) {
    s->done = 1; /* result dropped; freed with the connection */
    kx_reqlog_finish(s);
  } else {
    if (s->rc == 0)
      kx_slot_set_reply(s, export_reply(s, &s->buf, &s->len));
    else
      kx_slot_set_error(s, kx_slot_id(s), &s->err);
    kx_job_result_free(&s->res);
    kx_conn_flush(c);
    kx_conn_update(c);
  }
  kx_conn_unref(c); /* the job's */
  kx_conn_unref(c);
}

void kx_dispatch_payload(kx_conn *c) {
  kx_slot *s = c->rx;
  c->rx = NULL;
  kx_frame f;
  kx_decoder_take(&c->dec, &f);
  free(f.header); /* parsed; the job needs only the payload */
  f.header = NULL;
  s->frame = f;
  s->t0 = uv_hrtime();
  s->job.work = job_work;
  s->job.done = job_done;
  s->job.after = release_replaced;
  s->job.after_arg = c->set->store;
  c->refs++;
  kx_pool_submit(c->set->pool, &s->job);
}

/* ---- admission ----------------------------------------------------------- */

/* c->rx's budget is reserved: allocate its payload and read on. */
static void admit(kx_conn *c) {
  kx_slot *s = c->rx;
  s->inflight = c->bw.need;
  c->bw.need = 0;
  kx_error err;
  if (kx_decoder_accept(&c->dec, kx_request_payload_used(&s->req), &err) < 0) {
    c->rx = NULL;
    kx_slot_release(s);
    kx_decoder_discard(&c->dec); /* the stream stays in step; the request fails */
    kx_slot_set_error(s, kx_slot_id(s), &err);
    return;
  }
  if (c->dec.state == KX_DEC_DONE)
    kx_dispatch_payload(c);
}

/* The budget reserved c->bw.need bytes for c, which was waiting: its payload is allocated
 * and reading resumes. */
static void budget_granted(kx_budget_waiter *w) {
  kx_conn *c = (kx_conn *)((char *)w - offsetof(kx_conn, bw));
  c->refs++;
  if (c->rx != NULL)
    admit(c);
  kx_conn_flush(c);
  kx_conn_update(c);
  kx_conn_unref(c);
}

/* Judges an export header that kx_request_parse accepted: token, then size, then its
 * memory account against the whole budget. */
static int export_allowed(const kx_conn *c, const kx_request *req, uint64_t footprint,
                          kx_error *err) {
  const kx_config *cfg = c->set->cfg;
  if (cfg->has_token && (!req->has_token || !kx_token_equal(req->token, cfg->token)))
    return kx_fail(err, KX_E_UNAUTHORIZED,
                   req->has_token ? "token: wrong token" : "token: required by this daemon");
  uint64_t elements = (uint64_t)req->B * req->T * req->J;
  if (elements > cfg->max_elements)
    return kx_fail(err, KX_E_TOO_LARGE,
                   "arrays: samples (B=%" PRIu32 ") x frames (T=%" PRIu32 ") x joints (J=%" PRIu32
                   ") = %" PRIu64 " exceeds the limit of %" PRIu64 " (--max-elements)",
                   req->B, req->T, req->J, elements, cfg->max_elements);
  uint64_t limit = c->set->budget->limit;
  if (footprint > limit)
    return kx_fail(err, KX_E_TOO_LARGE,
                   "arrays: the export needs %" PRIu64 " bytes of memory (payload %" PRIu64
                   " + working set), over the limit of %" PRIu64 " (--max-inflight)",
                   footprint, kx_request_payload_used(req), limit);
  return 0;
}

void kx_dispatch_stats_now(const kx_conn_set *set, kx_stats_now *now) {
  *now = (kx_stats_now){
      .now_ns = uv_hrtime(),
      .queue_depth = kx_pool_queue_depth(set->pool),
      .workers_busy = kx_pool_busy(set->pool),
      .inflight_bytes = set->budget->used,
      .inflight_limit = set->budget->limit,
      .inflight_waiting = (uint64_t)set->budget->n_waiting,
  };
  kx_stats_heap(now);
}

char *kx_conn_set_metrics_text(const kx_conn_set *set) {
  kx_stats_now now;
  kx_dispatch_stats_now(set, &now);
  return set->metrics != NULL ? kx_metrics_text(set->metrics, set->stats, &now) : NULL;
}

static int stats_reply(const kx_slot *s, uint8_t **out, size_t *out_len) {
  const kx_conn_set *set = s->conn->set;
  kx_stats_now now;
  kx_dispatch_stats_now(set, &now);
  /* this request is counted once it is answered, so the text does not include it */
  char *text = s->req.prometheus && set->metrics != NULL
                   ? kx_metrics_text(set->metrics, set->stats, &now) /* the same gauges */
                   : NULL;
  int rc = s->req.prometheus && text == NULL
               ? (*out = NULL, -1)
               : kx_stats_reply(set->stats, kx_slot_id(s), &now, text, out, out_len);
  free(text);
  return rc;
}

void kx_dispatch_header(kx_conn *c) {
  kx_conn_set *set = c->set;
  kx_decoder *d = &c->dec;
  kx_stats_add(&set->stats->requests, 1);
  uint64_t frame_bytes = KXP_PREFIX_LEN + (uint64_t)d->cur.header_len + d->cur.payload_len;
  /* where this frame started in the connection's byte stream (headers come through rbuf) */
  uint64_t end = c->bytes_read - (uint64_t)(c->rlen - c->roff);
  uint64_t start = end - (KXP_PREFIX_LEN + (uint64_t)d->cur.header_len);
  kx_slot *s = kx_slot_new(c);
  if (s == NULL) {
    kx_conn_close(c);
    return;
  }
  s->bytes_in = frame_bytes;
  kx_error err;
  kx_error_clear(&err);
  const char *hdr = d->cur.header;
  uint32_t hlen = d->cur.header_len;
  uint64_t plen = d->cur.payload_len;

  /* Decided before the header is looked at: a request that came after the shutdown gets
   * shutting_down whatever its header holds, and is the connection's last. */
  if (set->shutting_down && start >= c->owed_until) {
    kx_error ignored; /* parsed only to echo the id; other problems do not matter now */
    kx_request_parse(hdr, hlen, plen, &s->req, &ignored);
    kx_fail(&err, KX_E_SHUTTING_DOWN, "the daemon is shutting down");
    kx_slot_close_after(s);
    goto refuse;
  }
  if (kx_request_parse(hdr, hlen, plen, &s->req, &err) < 0)
    goto refuse;
  switch (s->req.op) {
  case KX_OP_PING:
    kx_decoder_discard(d); /* a payload, if any, means nothing to ping */
    kx_slot_set_reply(s, ping_reply(s, &s->buf, &s->len));
    return;
  case KX_OP_STATS:
    kx_decoder_discard(d);
    kx_slot_set_reply(s, stats_reply(s, &s->buf, &s->len));
    return;
  case KX_OP_EXPORT: {
    /* a store that buffers files (S3) writes a request's files one at a time */
    uint64_t footprint = kx_request_footprint(&s->req) + kx_store_file_buffer_bytes(set->store);
    if (export_allowed(c, &s->req, footprint, &err) < 0)
      goto refuse;
    c->rx = s;
    c->bw.granted = budget_granted;
    if (kx_budget_take(set->budget, &c->bw, footprint))
      admit(c);
    /* else: queued for the budget (c->bw.queued), reading paused until granted */
    return;
  }
  }
  kx_fail(&err, KX_E_INTERNAL, "op: unhandled");
refuse:
  kx_decoder_discard(d); /* its payload bytes are read into rbuf and dropped */
  kx_slot_set_error(s, kx_slot_id(s), &err);
}
