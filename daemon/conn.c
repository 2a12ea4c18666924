/* One connection; see conn.h. Every frame gets a slot in a FIFO as soon as its header is
 * complete; the slot is filled immediately (ping, stats, errors: the payload, if any, is
 * then read and dropped, never stored) or when its export comes back from the pool, and
 * replies leave from the head of the FIFO only, so pipelined requests are answered in
 * order however the workers finish. An export's payload is allocated only once its header
 * has passed every check (token and --max-elements included) and the daemon-wide
 * --max-inflight budget has room for it. */
#include "conn.h"

#include <cjson/cJSON.h>
#include <inttypes.h>
#include <linux/sockios.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>

#include "config.h"
#include "request.h"
#include "log.h"
#include "pool.h"
#include "server.h"
#include "stats.h"
#include "token.h"

struct kx_slot {
  kx_slot *next;
  kx_conn *conn;
  int done;
  int close_after; /* the connection closes once this reply is written */
  uint8_t *buf;    /* the reply frame */
  size_t len;
  uint64_t t0;     /* uv_hrtime() when the frame was complete */
  uint64_t inflight; /* bytes of the --max-inflight budget this slot holds */
  /* export only */
  kx_pool_job job;
  kx_frame frame;
  kx_request req;
  kx_job_result res;
  kx_error err;
  int rc;
  atomic_int cancelled; /* set by the loop when shutdown's grace ends, read by the worker */
};

/* A reply handed to libuv. The slot (some 8 KiB, most of it the parsed request) is freed
 * at once, so a client that does not read its replies holds only these and the reply
 * bytes, and reply_bytes (which pauses reading past cfg->max_reply_bytes) counts both. */
typedef struct kx_write {
  uv_write_t req;
  kx_conn *conn;
  uint8_t *buf;
  size_t len;
  int close_after;
} kx_write;

static size_t reply_cost(size_t len) { return len + sizeof(kx_write); }

static void conn_flush(kx_conn *c);
static void conn_update(kx_conn *c);

/* ---- lifetime ---------------------------------------------------------- */

/* The slot's payload memory is gone (or never came): its budget goes back. */
static void slot_release(kx_slot *s) {
  if (s->inflight == 0)
    return;
  uint64_t n = s->inflight;
  s->inflight = 0;
  kx_server_budget_release(s->conn->srv, n);
}

static void slot_free(kx_slot *s) {
  slot_release(s);
  kx_frame_free(&s->frame);
  kx_job_result_free(&s->res);
  free(s->buf);
  free(s);
}

static void conn_unref(kx_conn *c) {
  if (--c->refs > 0)
    return;
  kx_server *srv = c->srv;
  while (c->head != NULL) {
    kx_slot *s = c->head;
    c->head = s->next;
    slot_free(s);
  }
  free(c);
  kx_server_conn_freed(srv);
}

/* Nothing is read any more: the read buffer and a partly received frame (up to a whole
 * payload) go now, not when the last job holding the connection comes back. */
static void on_close(uv_handle_t *h) {
  kx_conn *c = h->data;
  kx_decoder_reset(&c->dec);
  if (c->rx != NULL) { /* its payload went with the decoder */
    slot_release(c->rx);
    c->rx = NULL;
  }
  free(c->rbuf);
  c->rbuf = NULL;
  conn_unref(c);
}

static void on_timer_closed(uv_handle_t *h) { conn_unref(h->data); }

void kx_conn_cancel(kx_conn *c) {
  /* Exports still waiting for a worker are skipped (what makes --grace a bound); one
   * already running is not interrupted and finishes. */
  for (kx_slot *s = c->head; s != NULL; s = s->next)
    if (!s->done)
      atomic_store(&s->cancelled, 1);
}

void kx_conn_close(kx_conn *c) {
  if (c->closing)
    return;
  c->closing = 1;
  c->reading = 0; /* uv_close stops reading */
  kx_server_conn_closing(c->srv, c);
  if (c->timer_open)
    uv_close((uv_handle_t *)&c->timer, on_timer_closed);
  uv_close(&c->u.handle, on_close);
}

static int conn_idle(const kx_conn *c) {
  return c->n_slots == 0 && c->writes == 0 && !kx_decoder_partial(&c->dec) &&
         c->roff == c->rlen;
}

/* Idle as --idle-timeout sees it. With --frame-timeout on, that governs a frame under way,
 * so such a connection is not idle. With it off, a frame under way does not count, or one
 * stray byte would keep a connection forever: what counts is work for it, requests queued,
 * running or answered but not yet written, and waiting for the --max-inflight budget (the
 * daemon's doing); the slot of an admitted export whose payload is being received is the
 * client's to complete. The clock is then reset by every byte received (on_read). */
static int conn_idle_timed(const kx_conn *c) {
  if (c->srv->cfg->frame_timeout_s > 0)
    return conn_idle(c);
  int receiving = c->rx != NULL && !c->waiting;
  return !c->waiting && c->n_slots - receiving == 0 && c->writes == 0;
}

/* ---- replies ----------------------------------------------------------- */

static kx_slot *slot_new(kx_conn *c) {
  kx_slot *s = calloc(1, sizeof *s);
  if (s == NULL)
    return NULL;
  s->conn = c;
  s->t0 = uv_hrtime();
  atomic_init(&s->cancelled, 0);
  if (c->tail != NULL)
    c->tail->next = s;
  else
    c->head = s;
  c->tail = s;
  c->n_slots++;
  return s;
}

/* The slot's reply is ready (buf/len set, or NULL when encoding ran out of memory). */
static void slot_ready(kx_slot *s) {
  s->done = 1;
  s->conn->reply_bytes += reply_cost(s->len);
}

/* This reply is the connection's last: read nothing more, close once it is written. */
static void slot_close_after(kx_slot *s) {
  s->close_after = 1;
  s->conn->fatal = 1;
}

/* The slot's reply frame was built into buf/len with result rc (0, or -1 and buf NULL). */
static void slot_set_reply(kx_slot *s, int rc) {
  if (rc < 0)
    slot_close_after(s); /* out of memory: a missing reply would break the order */
  slot_ready(s);
}

static void slot_set_error(kx_slot *s, const char *id, const kx_error *err) {
  atomic_fetch_add(&s->conn->srv->stats.errors, 1);
  slot_set_reply(s, kx_reply_error_frame(id, err, &s->buf, &s->len));
}

static const char *slot_id(const kx_slot *s) { return s->req.has_id ? s->req.id : NULL; }

/* ---- lingering close ---------------------------------------------------- */

/* Closing a TCP socket whose input is not all read makes the kernel answer with a reset,
 * which throws away whatever we sent that the peer has not acknowledged yet: the last
 * reply (busy, bad_frame, too_large, shutting_down), typically while the client is still
 * streaming a payload or reading slowly. So after the last reply the write side is shut
 * (the peer reads the reply, then end of stream) and input is read and dropped until the
 * peer closes, for at most KX_LINGER_MS. A client that keeps streaming is cut off sooner,
 * after KX_LINGER_BYTES, but only once the kernel reports everything we sent as
 * acknowledged, so the reset can no longer take the reply with it. A Unix socket needs none
 * of this: what we sent waits in the peer's queue whatever we do. */
#define KX_LINGER_MS 2000
#define KX_LINGER_BYTES ((uint64_t)1 << 20)
#define KX_DISCARD_BUFFER 4096 /* for connections that never had a read buffer (busy) */

static int conn_all_acked(const kx_conn *c) {
  uv_os_fd_t fd;
  int unacked = 0;
  if (uv_fileno(&c->u.handle, &fd) != 0 || ioctl(fd, SIOCOUTQ, &unacked) != 0)
    return 1; /* cannot tell: the byte cap alone decides */
  return unacked == 0;
}

static void on_linger_alloc(uv_handle_t *h, size_t suggested, uv_buf_t *buf) {
  (void)suggested;
  kx_conn *c = h->data;
  *buf = uv_buf_init((char *)c->rbuf, (unsigned)c->rbuf_size);
}

static void on_linger_read(uv_stream_t *st, ssize_t nread, const uv_buf_t *buf) {
  (void)buf;
  kx_conn *c = st->data;
  if (nread < 0) { /* end of stream (or an error): closing now resets nothing */
    kx_conn_close(c);
    return;
  }
  kx_stats_add(&c->srv->stats.bytes_in, (uint64_t)nread);
  c->discarded += (uint64_t)nread;
  if (c->discarded > KX_LINGER_BYTES && conn_all_acked(c))
    kx_conn_close(c);
}

static void on_linger_timeout(uv_timer_t *t) { kx_conn_close(t->data); }

static void on_shutdown(uv_shutdown_t *req, int status) {
  (void)req; /* a failure shows as a read error, or the timer ends it */
  (void)status;
}

/* The last reply has been written: close, at once or after lingering (see above). */
static void conn_linger(kx_conn *c) {
  if (c->closing)
    return;
  if (c->eof || c->u.handle.type != UV_TCP) {
    kx_conn_close(c); /* nothing more will come, or nothing is lost by a close */
    return;
  }
  if (c->reading) {
    uv_read_stop(&c->u.stream);
    c->reading = 0;
  }
  if (c->rbuf == NULL) {
    c->rbuf = malloc(KX_DISCARD_BUFFER);
    c->rbuf_size = KX_DISCARD_BUFFER;
  }
  if (c->rbuf == NULL || !c->timer_open) {
    kx_conn_close(c);
    return;
  }
  c->lingering = 1; /* the idle and frame timeouts are over: the timer is the linger's */
  c->timer_due = 0;
  if (uv_timer_start(&c->timer, on_linger_timeout, KX_LINGER_MS, 0) != 0 ||
      uv_shutdown(&c->shutdown_req, &c->u.stream, on_shutdown) != 0 ||
      uv_read_start(&c->u.stream, on_linger_alloc, on_linger_read) != 0)
    kx_conn_close(c);
}

static void on_write(uv_write_t *req, int status) {
  kx_write *w = req->data;
  kx_conn *c = w->conn;
  c->writes--;
  c->reply_bytes -= reply_cost(w->len);
  if (status == 0)
    kx_stats_add(&c->srv->stats.bytes_out, w->len);
  int last = w->close_after;
  free(w->buf);
  free(w);
  if (status < 0) {
    kx_conn_close(c);
    return;
  }
  if (last) {
    conn_linger(c);
    return;
  }
  conn_update(c);
}

/* Hands every finished reply at the head of the FIFO to libuv, up to a connection's last. */
static void conn_flush(kx_conn *c) {
  while (!c->closing && !c->sent_last && c->head != NULL && c->head->done) {
    kx_slot *s = c->head;
    c->head = s->next;
    if (c->head == NULL)
      c->tail = NULL;
    c->n_slots--;
    s->next = NULL;
    kx_write *w = s->buf != NULL ? malloc(sizeof *w) : NULL;
    if (w == NULL) { /* could not encode a reply: the client cannot be answered */
      c->reply_bytes -= reply_cost(s->len);
      slot_free(s);
      kx_conn_close(c);
      return;
    }
    w->req.data = w;
    w->conn = c;
    w->buf = s->buf;
    w->len = s->len;
    w->close_after = s->close_after;
    s->buf = NULL;
    slot_free(s);
    uv_buf_t b = uv_buf_init((char *)w->buf, (unsigned)w->len);
    int rc = uv_write(&w->req, &c->u.stream, &b, 1, on_write);
    if (rc < 0) {
      c->reply_bytes -= reply_cost(w->len);
      free(w->buf);
      free(w);
      kx_conn_close(c);
      return;
    }
    c->writes++;
    c->bytes_queued += w->len;
    if (w->close_after)
      c->sent_last = 1; /* nothing may follow it, even a reply already done */
  }
}

/* ---- requests ---------------------------------------------------------- */

static void job_work(kx_pool_job *j) {
  kx_slot *s = (kx_slot *)((char *)j - offsetof(kx_slot, job));
  kx_store *store = s->conn->srv->store; /* never changes while the server runs */
  kx_error_clear(&s->err);
  /* skipped when the connection closed before a worker got to it (kx_conn_close); an export
   * that has started is not interrupted */
  if (atomic_load(&s->cancelled))
    s->rc = kx_fail(&s->err, KX_E_SHUTTING_DOWN, "the connection closed before the export ran");
  else
    s->rc = kx_request_export(store, &s->req, s->frame.payload, &s->res, &s->err);
  kx_frame_free(&s->frame); /* free the payload here, not on the loop thread */
}

static int export_reply(const kx_slot *s, uint8_t **out, size_t *out_len) {
  cJSON *o = kx_reply_begin(slot_id(s), 1);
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
  cJSON *o = kx_reply_begin(slot_id(s), 1);
  if (o != NULL && cJSON_AddStringToObject(o, "version", KXP_VERSION) == NULL) {
    cJSON_Delete(o);
    o = NULL;
  }
  return kx_reply_end(o, out, out_len);
}

static void job_done(kx_pool_job *j) {
  kx_slot *s = (kx_slot *)((char *)j - offsetof(kx_slot, job));
  kx_conn *c = s->conn;
  c->refs++; /* the budget's wake-ups below may run other connections' code */
  slot_release(s); /* job_work freed the payload */
  if (s->rc == 0)
    kx_stats_add(&c->srv->stats.files_written, (uint64_t)s->res.n_paths);
  if (c->closing) {
    s->done = 1; /* result dropped; freed with the connection */
  } else {
    if (s->rc == 0)
      slot_set_reply(s, export_reply(s, &s->buf, &s->len));
    else
      slot_set_error(s, slot_id(s), &s->err);
    kx_job_result_free(&s->res);
    conn_flush(c);
    conn_update(c);
  }
  c->refs--; /* the job's: never the last, the one taken above still holds c */
  conn_unref(c);
}

/* ---- requests ---------------------------------------------------------- */

/* Bytes of the payload the request's arrays use: the end of the last one. The bytes past
 * it are read and dropped, so a declared payload_len larger than the arrays need takes no
 * memory. */
static uint64_t payload_used(const kx_request *req) {
  uint64_t end = 0;
  for (int i = 0; i < req->n_arrays; i++) {
    const kx_array_desc *a = &req->arrays[i];
    if (a->nbytes > 0 && a->offset + a->nbytes > end)
      end = a->offset + a->nbytes;
  }
  return end;
}

/* The admitted export's payload is complete: hand it to the pool. */
static void payload_done(kx_conn *c) {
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
  c->refs++;
  kx_pool_submit(&c->srv->pool, &s->job);
}

/* c->rx's budget is reserved: allocate its payload and read on. */
static void conn_admit(kx_conn *c) {
  kx_slot *s = c->rx;
  s->inflight = c->wait_need;
  c->wait_need = 0;
  kx_error err;
  if (kx_decoder_accept(&c->dec, s->inflight, &err) < 0) {
    c->rx = NULL;
    slot_release(s);
    kx_decoder_discard(&c->dec); /* the stream stays in step; the request fails */
    slot_set_error(s, slot_id(s), &err);
    return;
  }
  if (c->dec.state == KX_DEC_DONE)
    payload_done(c);
}

void kx_conn_budget_granted(kx_conn *c) {
  c->refs++;
  if (c->rx != NULL)
    conn_admit(c);
  conn_flush(c);
  conn_update(c);
  conn_unref(c);
}

/* Judges an export header that kx_request_parse accepted: token, then size. */
static int export_allowed(const kx_conn *c, const kx_request *req, kx_error *err) {
  const kx_config *cfg = c->srv->cfg;
  if (cfg->has_token && (!req->has_token || !kx_token_equal(req->token, cfg->token)))
    return kx_fail(err, KX_E_UNAUTHORIZED,
                   req->has_token ? "token: wrong token" : "token: required by this daemon");
  uint64_t elements = (uint64_t)req->B * req->T * req->J;
  if (elements > cfg->max_elements)
    return kx_fail(err, KX_E_TOO_LARGE,
                   "arrays: samples (B=%" PRIu32 ") x frames (T=%" PRIu32 ") x joints (J=%" PRIu32
                   ") = %" PRIu64 " exceeds the limit of %" PRIu64 " (--max-elements)",
                   req->B, req->T, req->J, elements, cfg->max_elements);
  return 0;
}

/* A frame's header is complete (the decoder waits in HEADER_READY): parse and judge it
 * here, before anything is allocated for its payload, and answer it, queue it for the
 * budget, or start reading its payload. */
static void handle_header(kx_conn *c) {
  kx_server *srv = c->srv;
  kx_decoder *d = &c->dec;
  kx_stats_add(&srv->stats.requests, 1);
  /* where this frame started in the connection's byte stream (headers come through rbuf) */
  uint64_t end = c->bytes_read - (uint64_t)(c->rlen - c->roff);
  uint64_t start = end - (KXP_PREFIX_LEN + (uint64_t)d->cur.header_len);
  kx_slot *s = slot_new(c);
  if (s == NULL) {
    kx_conn_close(c);
    return;
  }
  kx_error err;
  kx_error_clear(&err);
  const char *hdr = d->cur.header;
  uint32_t hlen = d->cur.header_len;
  uint64_t plen = d->cur.payload_len;

  /* Decided before the header is looked at: a request that came after the shutdown gets
   * shutting_down whatever its header holds, and is the connection's last. */
  if (srv->shutting_down && start >= c->owed_until) {
    kx_error ignored; /* parsed only to echo the id; other problems do not matter now */
    kx_request_parse(hdr, hlen, plen, &s->req, &ignored);
    kx_fail(&err, KX_E_SHUTTING_DOWN, "the daemon is shutting down");
    slot_close_after(s);
    goto refuse;
  }
  if (kx_request_parse(hdr, hlen, plen, &s->req, &err) < 0)
    goto refuse;
  switch (s->req.op) {
  case KX_OP_PING:
    kx_decoder_discard(d); /* a payload, if any, means nothing to ping */
    slot_set_reply(s, ping_reply(s, &s->buf, &s->len));
    return;
  case KX_OP_STATS: {
    kx_decoder_discard(d);
    kx_stats_now now = {
        .now_ns = uv_hrtime(),
        .queue_depth = kx_pool_queue_depth(&srv->pool),
        .workers_busy = kx_pool_busy(&srv->pool),
        .inflight_bytes = srv->inflight,
        .inflight_limit = srv->cfg->max_inflight,
        .inflight_waiting = (uint64_t)srv->n_waiting,
    };
    slot_set_reply(s, kx_stats_reply(&srv->stats, slot_id(s), &now, &s->buf, &s->len));
    return;
  }
  case KX_OP_EXPORT:
    if (export_allowed(c, &s->req, &err) < 0)
      goto refuse;
    c->rx = s;
    uint64_t need = payload_used(&s->req);
    if (kx_server_budget_take(srv, c, need)) {
      c->wait_need = need;
      conn_admit(c);
    }
    /* else: queued for the budget (c->waiting), reading paused until granted */
    return;
  }
  kx_fail(&err, KX_E_INTERNAL, "op: unhandled");
refuse:
  kx_decoder_discard(d); /* its payload bytes are read into rbuf and dropped */
  slot_set_error(s, slot_id(s), &err);
}

/* ---- reading ----------------------------------------------------------- */

/* Inside a frame whose payload is being read (stored or dropped): finishing it takes no
 * more memory, so backpressure waits for the frame's end and the client is never stalled
 * mid-frame (where it could hold budget indefinitely). */
static int conn_in_payload(const kx_conn *c) {
  return c->dec.state == KX_DEC_PAYLOAD || c->dec.state == KX_DEC_DISCARD;
}

static int conn_paused(const kx_conn *c) {
  if (c->waiting)
    return 1;
  if (conn_in_payload(c))
    return 0;
  return c->n_slots >= c->srv->cfg->max_outstanding ||
         c->reply_bytes > c->srv->cfg->max_reply_bytes;
}

/* An error that ends the connection: answered without an id (after the replies owed),
 * then closed. */
static void conn_fail_frame(kx_conn *c, const kx_error *err) {
  c->fatal = 1;
  kx_slot *s = slot_new(c);
  if (s == NULL) {
    kx_conn_close(c);
    return;
  }
  slot_close_after(s);
  kx_stats_add(&c->srv->stats.requests, 1);
  slot_set_error(s, NULL, err);
}

/* Feeds buffered bytes to the decoder, one frame at a time, until they are used up or
 * the connection must pause (the rest waits in rbuf). */
static void process_input(kx_conn *c) {
  c->processing = 1;
  while (c->roff < c->rlen && !c->closing && !c->fatal && !conn_paused(c)) {
    size_t used = 0;
    kx_error err;
    kx_error_clear(&err);
    int dropping = c->dec.state == KX_DEC_DISCARD;
    int rc = kx_decoder_feed(&c->dec, c->rbuf + c->roff, c->rlen - c->roff, &used, &err);
    c->roff += used;
    if (dropping)
      kx_stats_add(&c->srv->stats.discarded, used);
    if (rc == 2) {
      handle_header(c);
      conn_flush(c); /* a reply done at once leaves the FIFO now, so it does not pause us */
    } else if (rc == 1) {
      payload_done(c);
    } else if (rc < 0) {
      conn_fail_frame(c, &err); /* the stream is out of step */
    }
  }
  if (c->roff == c->rlen || c->fatal)
    c->roff = c->rlen = 0;
  c->processing = 0;
  conn_flush(c);
}

static void on_alloc(uv_handle_t *h, size_t suggested, uv_buf_t *buf) {
  (void)suggested;
  kx_conn *c = h->data;
  uint8_t *p = NULL;
  size_t n = kx_decoder_direct(&c->dec, &p);
  if (n > 0) {
    /* the payload is read straight into its final buffer */
    if (n > (size_t)1 << 30)
      n = (size_t)1 << 30;
    *buf = uv_buf_init((char *)p, (unsigned)n);
  } else {
    *buf = uv_buf_init((char *)c->rbuf, (unsigned)c->rbuf_size);
  }
}

/* The peer ended its side inside an admitted export's payload: that frame can never
 * complete, so its memory and budget go now and the request is answered bad_frame (a
 * half-closed client may still read it). A frame cut inside its prefix or header has no
 * slot and simply ends with the connection. */
static void conn_truncated(kx_conn *c) {
  kx_slot *s = c->rx;
  if (s == NULL)
    return;
  c->rx = NULL;
  uint64_t got = kx_decoder_frame_bytes(&c->dec);
  uint64_t want = KXP_PREFIX_LEN + (uint64_t)c->dec.cur.header_len + c->dec.cur.payload_len;
  kx_decoder_reset(&c->dec);
  slot_release(s);
  kx_error err;
  kx_fail(&err, KX_E_BAD_FRAME,
          "frame: the connection ended after %" PRIu64 " of the frame's %" PRIu64 " bytes", got,
          want);
  slot_set_error(s, slot_id(s), &err);
  conn_flush(c);
}

static void on_read(uv_stream_t *st, ssize_t nread, const uv_buf_t *buf) {
  kx_conn *c = st->data;
  if (nread < 0) {
    if (nread == UV_EOF) {
      /* a client may half-close after its last request and still read the replies */
      c->eof = 1;
      uv_read_stop(st);
      c->reading = 0;
      conn_truncated(c);
      conn_update(c);
    } else {
      kx_conn_close(c);
    }
    return;
  }
  if (nread == 0)
    return;
  kx_stats_add(&c->srv->stats.bytes_in, (uint64_t)nread);
  c->bytes_read += (uint64_t)nread;
  c->idle_since = uv_now(c->srv->loop);
  if ((uint8_t *)buf->base != c->rbuf) {
    if (kx_decoder_advance(&c->dec, (size_t)nread))
      payload_done(c);
  } else {
    c->roff = 0;
    c->rlen = (size_t)nread;
    process_input(c);
  }
  conn_update(c);
}

/* ---- timeouts ---------------------------------------------------------- */

static uint64_t to_ms(double s) { return (uint64_t)(s * 1000.0 + 0.5); }

/* "unix" or the TCP peer's address, for log lines. */
static void conn_peer(const kx_conn *c, char *out, size_t cap) {
  snprintf(out, cap, "unix");
  if (c->u.handle.type != UV_TCP)
    return;
  struct sockaddr_storage ss;
  int len = sizeof ss;
  char ip[INET6_ADDRSTRLEN] = "?";
  if (uv_tcp_getpeername(&c->u.tcp, (struct sockaddr *)&ss, &len) != 0)
    return;
  if (ss.ss_family == AF_INET6) {
    uv_ip6_name((struct sockaddr_in6 *)&ss, ip, sizeof ip);
    snprintf(out, cap, "tcp:[%s]:%d", ip, ntohs(((struct sockaddr_in6 *)&ss)->sin6_port));
  } else {
    uv_ip4_name((struct sockaddr_in *)&ss, ip, sizeof ip);
    snprintf(out, cap, "tcp:%s:%d", ip, ntohs(((struct sockaddr_in *)&ss)->sin_port));
  }
}

static void on_watch(uv_timer_t *t);

/* Replies are handed to libuv but some of their bytes are not in the kernel yet (its send
 * buffer is full: the client is not reading). *taken: the reply bytes the kernel has taken
 * so far, which grows only as the client reads. */
static int conn_write_stalled(const kx_conn *c, uint64_t *taken) {
  size_t unwritten = uv_stream_get_write_queue_size(&c->u.stream);
  *taken = c->bytes_queued - unwritten;
  return c->writes > 0 && unwritten > 0;
}

/* Brings the idle and frame clocks up to date after any change and sets the timer for the
 * nearer deadline (or stops it). */
static void conn_watch(kx_conn *c) {
  if (c->closing || c->lingering || !c->timer_open || !c->counted)
    return;
  const kx_config *cfg = c->srv->cfg;
  uint64_t now = uv_now(c->srv->loop);
  /* a frame is under way from its first byte (leftover bytes in rbuf count) to its end;
   * a frame ending and the next starting between two looks shows in dec.frames */
  int on = kx_decoder_partial(&c->dec) || c->roff < c->rlen;
  if (!on) {
    c->frame_on = 0;
    c->frame_running = 0;
  } else if (!c->frame_on || c->dec.frames != c->frame_seq) {
    c->frame_on = 1;
    c->frame_seq = c->dec.frames;
    c->frame_used = 0;
    c->frame_running = 0;
    c->frame_grace = 0;
  }
  int run = c->frame_on && c->reading;
  if (c->frame_running && !run) {
    c->frame_used += now - c->frame_since;
    c->frame_running = 0;
  } else if (!c->frame_running && run) {
    c->frame_since = now;
    c->frame_running = 1;
  }
  int idle = conn_idle_timed(c) && !c->eof && !c->fatal;
  if (idle && !c->was_idle)
    c->idle_since = now;
  c->was_idle = idle;
  /* replies libuv could not hand to the kernel: the clock restarts whenever the kernel takes
   * more of them (the client read some), whatever else the connection is doing */
  uint64_t taken;
  if (!conn_write_stalled(c, &taken)) {
    c->wstall_on = 0;
  } else if (!c->wstall_on || taken != c->wstall_mark) {
    c->wstall_on = 1;
    c->wstall_mark = taken;
    c->wstall_since = now;
  }

  uint64_t due = UINT64_MAX; /* none */
  if (c->frame_running && cfg->frame_timeout_s > 0) {
    uint64_t lim = to_ms(cfg->frame_timeout_s);
    due = c->frame_since + (lim > c->frame_used ? lim - c->frame_used : 0);
  }
  if (idle && cfg->idle_timeout_s > 0) {
    uint64_t d = c->idle_since + to_ms(cfg->idle_timeout_s);
    if (d < due)
      due = d;
  }
  if (c->wstall_on && cfg->idle_timeout_s > 0) {
    uint64_t d = c->wstall_since + to_ms(cfg->idle_timeout_s);
    if (d < due)
      due = d;
  }
  due = due == UINT64_MAX ? 0 : due < 1 ? 1 : due; /* 0 stands for "not set" */
  if (due == c->timer_due)
    return;
  c->timer_due = due;
  if (due == 0)
    uv_timer_stop(&c->timer);
  else
    uv_timer_start(&c->timer, on_watch, due > now ? due - now : 0, 0);
}

/* The frame under way did not complete in --frame-timeout seconds of reading: it is
 * dropped (its payload freed, its budget returned) and the connection closes after a
 * bad_frame reply, the request's own when its header had been judged. A frame whose request
 * was already answered (refused, or a ping or stats with a payload: the payload is being
 * dropped, and no export holds it as c->rx) gets no second reply: one reply per frame. */
static void frame_timeout(kx_conn *c) {
  const kx_config *cfg = c->srv->cfg;
  char peer[80];
  conn_peer(c, peer, sizeof peer);
  uint64_t got = kx_decoder_frame_bytes(&c->dec);
  int answered = c->rx == NULL && c->dec.state == KX_DEC_DISCARD;
  kx_error err;
  if (c->dec.state == KX_DEC_PREFIX || c->dec.state == KX_DEC_HEADER)
    kx_fail(&err, KX_E_BAD_FRAME,
            "frame: not complete within %g s (--frame-timeout); %" PRIu64 " bytes received",
            cfg->frame_timeout_s, got);
  else
    kx_fail(&err, KX_E_BAD_FRAME,
            "frame: not complete within %g s (--frame-timeout); %" PRIu64 " of %" PRIu64
            " bytes received", cfg->frame_timeout_s, got,
            KXP_PREFIX_LEN + (uint64_t)c->dec.cur.header_len + c->dec.cur.payload_len);
  kx_log("connection %s: %s; %s", peer, err.message,
         answered ? "its request was already answered; closing it without another reply"
                  : "closing it");
  atomic_fetch_add(&c->srv->stats.frame_timeouts, 1);
  kx_slot *s = c->rx;
  c->rx = NULL;
  kx_decoder_reset(&c->dec);
  c->roff = c->rlen = 0;
  if (answered) {
    c->fatal = 1; /* read nothing more; conn_update closes once the replies owed are out */
  } else if (s != NULL) {
    slot_release(s);
    c->fatal = 1;
    slot_close_after(s);
    slot_set_error(s, slot_id(s), &err);
    conn_flush(c);
  } else {
    conn_fail_frame(c, &err);
    conn_flush(c);
  }
  conn_update(c);
}

/* Bytes the kernel holds for us that the loop has not read yet (it runs timers before it
 * polls): a connection whose request is waiting there is not idle, however late the loop. */
static int conn_input_waiting(const kx_conn *c) {
  int queued = 0;
  uv_os_fd_t fd;
  return uv_fileno(&c->u.handle, &fd) == 0 && ioctl(fd, FIONREAD, &queued) == 0 && queued > 0;
}

static void on_watch(uv_timer_t *t) {
  kx_conn *c = t->data;
  c->timer_due = 0;
  if (c->closing || c->lingering)
    return;
  const kx_config *cfg = c->srv->cfg;
  uint64_t now = uv_now(c->srv->loop);
  uint64_t taken;
  if (c->wstall_on && cfg->idle_timeout_s > 0 &&
      now - c->wstall_since >= to_ms(cfg->idle_timeout_s) && conn_write_stalled(c, &taken) &&
      taken == c->wstall_mark) {
    /* it would hold its replies (up to max_reply_bytes) and a --max-connections place for
     * ever; exports it sent still run and commit, their replies are dropped */
    char peer[80];
    conn_peer(c, peer, sizeof peer);
    kx_log("connection %s: replies not read for %g s (--idle-timeout), %zu bytes unsent; "
           "closing it", peer, cfg->idle_timeout_s,
           uv_stream_get_write_queue_size(&c->u.stream));
    atomic_fetch_add(&c->srv->stats.idle_timeouts, 1);
    kx_conn_close(c);
    return;
  }
  if (c->frame_running && cfg->frame_timeout_s > 0 &&
      c->frame_used + (now - c->frame_since) >= to_ms(cfg->frame_timeout_s)) {
    if (!c->frame_grace && conn_input_waiting(c)) {
      /* the loop runs timers before it polls, so bytes that came in time wait there, maybe
       * the frame's last: read them first (once per frame, so a steady trickle cannot
       * put the deadline off). Not 0 ms: libuv would run this timer again in this pass. */
      c->frame_grace = 1;
      c->timer_due = now + 1;
      uv_timer_start(&c->timer, on_watch, 1, 0);
      return;
    }
    frame_timeout(c);
    return;
  }
  if (c->was_idle && conn_idle_timed(c) && cfg->idle_timeout_s > 0 &&
      now - c->idle_since >= to_ms(cfg->idle_timeout_s)) {
    if (conn_input_waiting(c)) { /* it is read in this iteration's poll */
      c->idle_since = now;
      conn_watch(c);
      return;
    }
    char peer[80];
    conn_peer(c, peer, sizeof peer);
    kx_log("connection %s: idle for %g s (--idle-timeout)%s; closing it", peer,
           cfg->idle_timeout_s,
           conn_idle(c) ? "" : " inside a frame (--frame-timeout is off)");
    atomic_fetch_add(&c->srv->stats.idle_timeouts, 1);
    kx_conn_close(c);
    return;
  }
  conn_watch(c);
}

/* Re-evaluates reading, pausing, closing and the timers after anything changed. */
static void conn_update(kx_conn *c) {
  if (c->closing || c->processing || c->lingering)
    return;
  if (!c->fatal && !conn_paused(c) && c->roff < c->rlen) {
    process_input(c); /* bytes kept back while paused */
    if (c->closing)
      return;
  }
  int want = !c->fatal && !c->eof && c->counted && !conn_paused(c) && c->roff == c->rlen;
  if (want && !c->reading) {
    if (uv_read_start(&c->u.stream, on_alloc, on_read) == 0)
      c->reading = 1;
  } else if (!want && c->reading) {
    uv_read_stop(&c->u.stream);
    c->reading = 0;
  }
  /* nothing more will be read and everything is answered: close (a TCP peer that may
   * still be sending gets the lingering close, so our last reply is not reset away) */
  if ((c->eof || c->fatal) && c->n_slots == 0 && c->writes == 0 && c->roff == c->rlen) {
    conn_linger(c);
    return;
  }
  if (c->srv->shutting_down && conn_idle(c) && c->bytes_read >= c->owed_until) {
    kx_conn_close(c);
    return;
  }
  conn_watch(c);
}

void kx_conn_refresh(kx_conn *c) {
  c->refs++;
  conn_update(c);
  conn_unref(c);
}

void kx_conn_shutdown(kx_conn *c) {
  if (c->closing)
    return;
  /* Requests already sent are owed an answer: what was read, and what still waits in the
   * socket's receive buffer. */
  int queued = 0;
  uv_os_fd_t fd;
  if (uv_fileno(&c->u.handle, &fd) == 0 && ioctl(fd, FIONREAD, &queued) != 0)
    queued = 0;
  c->owed_until = c->bytes_read + (uint64_t)(queued > 0 ? queued : 0);
  conn_update(c);
}

int kx_conn_accept(kx_server *srv, uv_stream_t *listener, int busy, int *pending) {
  *pending = 1; /* until uv_accept has run */
  kx_conn *c = calloc(1, sizeof *c);
  if (c == NULL)
    return UV_ENOMEM;
  c->srv = srv;
  c->refs = 1;
  int rc = listener->type == UV_TCP ? uv_tcp_init(srv->loop, &c->u.tcp)
                                    : uv_pipe_init(srv->loop, &c->u.pipe, 0);
  if (rc != 0) {
    free(c);
    return rc;
  }
  *pending = 0; /* whatever uv_accept returns, the connection is off the listener */
  c->u.handle.data = c;
  srv->n_alive++;
  /* on the server's list before any close, which unlinks it */
  c->next = srv->conns;
  if (srv->conns != NULL)
    srv->conns->prev = c;
  srv->conns = c;
  kx_decoder_init(&c->dec, srv->cfg->max_header, srv->cfg->max_payload);
  kx_decoder_header_first(&c->dec);
  if (uv_timer_init(srv->loop, &c->timer) == 0) {
    c->timer.data = c;
    c->timer_open = 1;
    c->refs++; /* the timer's handle */
  }
  if ((rc = uv_accept(listener, &c->u.stream)) != 0) {
    kx_conn_close(c);
    return rc;
  }
  if (!c->timer_open) {
    kx_conn_close(c);
    return UV_ENOMEM;
  }
  if (listener->type == UV_TCP)
    uv_tcp_nodelay(&c->u.tcp, 1); /* small replies should not wait for Nagle */
  if (busy) {
    kx_slot *s = slot_new(c);
    if (s == NULL) {
      kx_conn_close(c);
      return UV_ENOMEM;
    }
    kx_error err;
    kx_fail(&err, KX_E_BUSY, "too many connections (limit %d)", srv->cfg->max_connections);
    slot_close_after(s);
    slot_set_error(s, NULL, &err);
    conn_flush(c);
    return 0;
  }
  c->rbuf = malloc(KX_READ_BUFFER); /* only a served connection reads requests */
  c->rbuf_size = KX_READ_BUFFER;
  if (c->rbuf == NULL) {
    kx_conn_close(c);
    return UV_ENOMEM;
  }
  c->counted = 1;
  srv->n_served++;
  atomic_fetch_add(&srv->stats.connections, 1);
  conn_update(c);
  return 0;
}
