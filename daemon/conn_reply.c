/* A connection's reply queue (see conn.c): the slots in request order, the finished ones
 * at its head handed to libuv, and the lingering close after the last reply. Part of the
 * connection unit (conn_internal.h). */
#include <linux/sockios.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <sys/ioctl.h>

#include "conn_internal.h"
#include "metrics.h"
#include "stats.h"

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

/* ---- a slot's lifetime ------------------------------------------------ */

void kx_slot_release(kx_slot *s) {
  if (s->inflight == 0)
    return;
  uint64_t n = s->inflight;
  s->inflight = 0;
  kx_budget_release(s->conn->set->budget, n);
}

void kx_slot_free(kx_slot *s) {
  kx_reqlog_finish(s); /* a request dropped with its connection, before its reply */
  kx_slot_release(s);
  kx_frame_free(&s->frame);
  kx_job_result_free(&s->res);
  free(s->buf);
  free(s);
}

/* ---- replies ----------------------------------------------------------- */

kx_slot *kx_slot_new(kx_conn *c) {
  kx_slot *s = calloc(1, sizeof *s);
  if (s == NULL)
    return NULL;
  s->conn = c;
  s->t0 = s->t_header = uv_hrtime();
  if (c->set->metrics != NULL)
    c->set->metrics->inflight_requests++;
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
void kx_slot_close_after(kx_slot *s) {
  s->close_after = 1;
  s->conn->fatal = 1;
}

/* The slot's reply frame was built into buf/len with result rc (0, or -1 and buf NULL). */
void kx_slot_set_reply(kx_slot *s, int rc) {
  if (rc < 0)
    kx_slot_close_after(s); /* out of memory: a missing reply would break the order */
  slot_ready(s);
  kx_reqlog_finish(s);
}

void kx_slot_set_error(kx_slot *s, const char *id, const kx_error *err) {
  atomic_fetch_add(&s->conn->set->stats->errors, 1);
  if (err != &s->err)
    s->err = *err;
  s->failed = 1;
  kx_slot_set_reply(s, kx_reply_error_frame(id, err, &s->buf, &s->len));
}

const char *kx_slot_id(const kx_slot *s) { return s->req.has_id ? s->req.id : NULL; }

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
  kx_stats_add(&c->set->stats->bytes_in, (uint64_t)nread);
  c->discarded += (uint64_t)nread;
  if (c->discarded > KX_LINGER_BYTES && conn_all_acked(c))
    kx_conn_close(c);
}

static void on_linger_timeout(uv_timer_t *t) { kx_conn_close(t->data); }

static void on_shutdown(uv_shutdown_t *req, int status) {
  (void)req; /* a failure shows as a read error, or the timer ends it */
  (void)status;
}

void kx_conn_linger(kx_conn *c) {
  if (c->closing)
    return;
  if (c->eof || c->u.handle.type != UV_TCP) {
    kx_conn_close(c); /* nothing more will come, or nothing is lost by a close */
    return;
  }
  if (c->reading) {
    kx_io_read_stop(c);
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
      kx_io_shutdown(c, &c->shutdown_req, on_shutdown) != 0 ||
      kx_io_read_start(c, on_linger_alloc, on_linger_read) != 0)
    kx_conn_close(c);
}

static void on_write(uv_write_t *req, int status) {
  kx_write *w = req->data;
  kx_conn *c = w->conn;
  c->writes--;
  c->reply_bytes -= reply_cost(w->len);
  if (status == 0)
    kx_stats_add(&c->set->stats->bytes_out, w->len);
  int last = w->close_after;
  free(w->buf);
  free(w);
  if (status < 0) {
    kx_conn_deaf(c);
    return;
  }
  if (last) {
    kx_conn_linger(c);
    return;
  }
  kx_conn_update(c);
}

/* A reply could not be written (the client closed without reading): the requests it has
 * already sent are still exported, as when it half-closes, and their replies dropped. */
void kx_conn_deaf(kx_conn *c) {
  c->deaf = 1;
  kx_conn_flush(c);
  kx_conn_update(c);
}

/* Hands every finished reply at the head of the FIFO to libuv, up to a connection's last
 * (or drops it when no reply can be written any more). */
void kx_conn_flush(kx_conn *c) {
  while (!c->closing && !c->sent_last && c->head != NULL && c->head->done) {
    kx_slot *s = c->head;
    c->head = s->next;
    if (c->head == NULL)
      c->tail = NULL;
    c->n_slots--;
    s->next = NULL;
    if (c->deaf) {
      c->reply_bytes -= reply_cost(s->len);
      if (s->close_after)
        c->fatal = 1; /* as after the last reply was sent: read no more */
      kx_slot_free(s);
      continue;
    }
    kx_write *w = s->buf != NULL ? malloc(sizeof *w) : NULL;
    if (w == NULL) { /* could not encode a reply: the client cannot be answered */
      c->reply_bytes -= reply_cost(s->len);
      kx_slot_free(s);
      kx_conn_close(c);
      return;
    }
    w->req.data = w;
    w->conn = c;
    w->buf = s->buf;
    w->len = s->len;
    w->close_after = s->close_after;
    s->buf = NULL;
    kx_slot_free(s);
    uv_buf_t b = uv_buf_init((char *)w->buf, (unsigned)w->len);
    int rc = kx_io_write(c, &w->req, &b, on_write);
    if (rc < 0) {
      c->reply_bytes -= reply_cost(w->len);
      free(w->buf);
      free(w);
      kx_conn_deaf(c);
      return;
    }
    c->writes++;
    c->bytes_queued += w->len;
    if (w->close_after)
      c->sent_last = 1; /* nothing may follow it, even a reply already done */
  }
}
