/* Connections: socket I/O and a connection's lifetime; see conn.h. Every frame gets a slot
 * in a FIFO as soon as its header is complete; the slot is filled immediately (ping, stats,
 * errors: the payload, if any, is then read and dropped, never stored) or when its export
 * comes back from the pool, and replies leave from the head of the FIFO only, so pipelined
 * requests are answered in order however the workers finish. The FIFO and the writes are
 * conn_reply.c's; what a frame's header leads to is dispatch.c's; the timeouts are
 * timeouts.c's. */
#include "conn.h"

#include <inttypes.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/socket.h>

#include "conn_internal.h"
#include "dispatch.h"
#include "metrics.h"
#include "net.h"
#include "timeouts.h"

/* ---- lifetime ---------------------------------------------------------- */

void kx_conn_unref(kx_conn *c) {
  if (--c->refs > 0)
    return;
  kx_conn_set *set = c->set;
  while (c->head != NULL) {
    kx_slot *s = c->head;
    c->head = s->next;
    kx_slot_free(s);
  }
  kx_tls_free(c->tls);
  free(c);
  set->n_alive--;
  set->on_freed(set);
}

/* Nothing is read any more: the read buffer and a partly received frame (up to a whole
 * payload) go now, not when the last job holding the connection comes back. */
static void on_close(uv_handle_t *h) {
  kx_conn *c = h->data;
  kx_decoder_reset(&c->dec);
  if (c->rx != NULL) { /* its payload went with the decoder */
    kx_slot_release(c->rx);
    c->rx = NULL;
  }
  free(c->rbuf);
  c->rbuf = NULL;
  kx_conn_unref(c);
}

static void on_timer_closed(uv_handle_t *h) { kx_conn_unref(h->data); }

/* Exports still waiting for a worker are skipped (what makes --grace a bound); one already
 * running is not interrupted and finishes. */
static void conn_cancel(kx_conn *c) {
  for (kx_slot *s = c->head; s != NULL; s = s->next)
    if (!s->done)
      atomic_store(&s->cancelled, 1);
}

/* The handle is being closed: off the set's list, out of the budget's queue (those behind
 * it may fit now) and no longer counted against max_connections. */
static void set_remove(kx_conn *c) {
  kx_conn_set *set = c->set;
  kx_budget_cancel(set->budget, &c->bw);
  if (c->prev != NULL)
    c->prev->next = c->next;
  else
    set->head = c->next;
  if (c->next != NULL)
    c->next->prev = c->prev;
  c->prev = c->next = NULL;
  if (c->counted) {
    set->n_served--;
    atomic_fetch_sub(&set->stats->connections, 1);
  }
}

void kx_conn_close(kx_conn *c) {
  if (c->closing)
    return;
  c->closing = 1;
  if (c->id != 0)
    kx_reqlog_conn(c, 0);
  c->reading = 0; /* uv_close stops reading */
  set_remove(c);
  if (c->timer_open)
    uv_close((uv_handle_t *)&c->timer, on_timer_closed);
  kx_tls_close(c);
  uv_close(&c->u.handle, on_close);
}


int kx_conn_idle(const kx_conn *c) {
  return c->n_slots == 0 && c->writes == 0 && !kx_decoder_partial(&c->dec) && c->roff == c->rlen &&
         !kx_tls_handshaking(c) && kx_tls_buffered(c) == 0;
}

int kx_conn_input_queued(const kx_conn *c) {
  size_t n = (size_t)kx_io_kernel_queued(c) + kx_tls_buffered(c);
  return n > INT_MAX ? INT_MAX : (int)n;
}

void kx_conn_peer(const kx_conn *c, char *out, size_t cap) {
  if (c->peer[0] != '\0') {
    snprintf(out, cap, "%s", c->peer);
    return;
  }
  uv_os_fd_t fd;
  char addr[KX_NET_ADDR_TEXT] = "?";
  int have_fd = uv_fileno(&c->u.handle, &fd) == 0;
  if (c->u.handle.type != UV_TCP) {
    /* who wrote: the peer process's credentials, as the kernel saw them at connect */
    struct ucred cr;
    socklen_t len = sizeof cr;
    if (have_fd && getsockopt(fd, SOL_SOCKET, SO_PEERCRED, &cr, &len) == 0)
      snprintf(out, cap, "unix:uid=%u,pid=%ld", (unsigned)cr.uid, (long)cr.pid);
    else
      snprintf(out, cap, "unix");
    return;
  }
  if (have_fd)
    kx_net_socket_text(fd, 1, addr, sizeof addr);
  snprintf(out, cap, "tcp:%s", addr);
}

/* ---- reading ----------------------------------------------------------- */

/* Inside a frame whose payload is being read (stored or dropped): finishing it takes no
 * more memory, so backpressure waits for the frame's end and the client is never stalled
 * mid-frame (where it could hold budget indefinitely). */
static int conn_in_payload(const kx_conn *c) {
  return c->dec.state == KX_DEC_PAYLOAD || c->dec.state == KX_DEC_DISCARD;
}

static int conn_paused(const kx_conn *c) {
  if (c->bw.queued)
    return 1;
  if (conn_in_payload(c))
    return 0;
  return c->n_slots >= c->set->cfg->max_outstanding ||
         c->reply_bytes > c->set->cfg->max_reply_bytes;
}

/* An error that ends the connection: answered without an id (after the replies owed),
 * then closed. */
void kx_conn_fail_frame(kx_conn *c, const kx_error *err) {
  c->fatal = 1;
  kx_slot *s = kx_slot_new(c);
  if (s == NULL) {
    kx_conn_close(c);
    return;
  }
  kx_slot_close_after(s);
  kx_stats_add(&c->set->stats->requests, 1);
  kx_slot_set_error(s, NULL, err);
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
      kx_stats_add(&c->set->stats->discarded, used);
    if (rc == 2) {
      kx_dispatch_header(c);
      kx_conn_flush(c); /* a reply done at once leaves the FIFO now, so it does not pause us */
    } else if (rc == 1) {
      kx_dispatch_payload(c);
    } else if (rc < 0) {
      kx_conn_fail_frame(c, &err); /* the stream is out of step */
    }
  }
  if (c->roff == c->rlen || c->fatal)
    c->roff = c->rlen = 0;
  c->processing = 0;
  kx_conn_flush(c);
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
  kx_slot_release(s);
  kx_error err;
  kx_fail(&err, KX_E_BAD_FRAME,
          "frame: the connection ended after %" PRIu64 " of the frame's %" PRIu64 " bytes", got,
          want);
  kx_slot_set_error(s, kx_slot_id(s), &err);
  kx_conn_flush(c);
}

static void on_read(uv_stream_t *st, ssize_t nread, const uv_buf_t *buf) {
  kx_conn *c = st->data;
  if (nread < 0) {
    /* a client may half-close after its last request and still read the replies; a reset
     * comes only once every byte it sent has been read (what it sent is still exported) */
    if (nread == UV_EOF || (nread == UV_ECONNRESET && c->u.handle.type != UV_TCP)) {
      c->eof = 1;
      kx_io_read_stop(c);
      c->reading = 0;
      conn_truncated(c);
      kx_conn_update(c);
    } else {
      kx_conn_close(c);
    }
    return;
  }
  if (nread == 0)
    return;
  kx_stats_add(&c->set->stats->bytes_in, (uint64_t)nread);
  c->bytes_read += (uint64_t)nread;
  kx_timeouts_input(c);
  if ((uint8_t *)buf->base != c->rbuf) {
    if (kx_decoder_advance(&c->dec, (size_t)nread))
      kx_dispatch_payload(c);
  } else {
    c->roff = 0;
    c->rlen = (size_t)nread;
    process_input(c);
  }
  kx_conn_update(c);
}

void kx_conn_update(kx_conn *c) {
  if (c->closing || c->processing || c->lingering)
    return;
  if (!c->fatal && !conn_paused(c) && c->roff < c->rlen) {
    process_input(c); /* bytes kept back while paused */
    if (c->closing)
      return;
  }
  int want = !c->fatal && !c->eof && c->counted && !conn_paused(c) && c->roff == c->rlen;
  if (want && !c->reading) {
    if (kx_io_read_start(c, on_alloc, on_read) == 0)
      c->reading = 1;
  } else if (!want && c->reading) {
    kx_io_read_stop(c);
    c->reading = 0;
  }
  /* nothing more will be read and everything is answered: close (a TCP peer that may
   * still be sending gets the lingering close, so our last reply is not reset away) */
  if ((c->eof || c->fatal) && c->n_slots == 0 && c->writes == 0 && c->roff == c->rlen) {
    kx_conn_linger(c);
    return;
  }
  if (c->set->shutting_down && kx_conn_idle(c) && kx_io_bytes_in(c) >= c->owed_until) {
    kx_conn_close(c);
    return;
  }
  kx_timeouts_watch(c);
}

/* ---- the set ------------------------------------------------------------- */

static void conn_refresh(kx_conn *c) {
  c->refs++;
  kx_conn_update(c);
  kx_conn_unref(c);
}

void kx_conn_set_refresh(kx_conn_set *set) {
  for (kx_conn *c = set->head, *next; c != NULL; c = next) {
    next = c->next; /* a refresh may close (and unlink) c */
    conn_refresh(c);
  }
}

static void conn_shutdown(kx_conn *c) {
  if (c->closing)
    return;
  /* Requests already sent are owed an answer: what was read, and what still waits in the
   * socket's receive buffer. */
  c->owed_until = kx_io_bytes_in(c) + (uint64_t)kx_io_kernel_queued(c);
  kx_conn_update(c);
}

void kx_conn_set_shutdown(kx_conn_set *set) {
  set->shutting_down = 1;
  for (kx_conn *c = set->head, *next; c != NULL; c = next) {
    next = c->next; /* conn_shutdown may close (and unlink) c */
    conn_shutdown(c);
  }
}

int kx_conn_set_close_all(kx_conn_set *set) {
  int n = 0;
  while (set->head != NULL) { /* close unlinks */
    conn_cancel(set->head);
    kx_conn_close(set->head);
    n++;
  }
  return n;
}

int kx_conn_accept(kx_conn_set *set, uv_stream_t *listener, int busy, int *pending) {
  *pending = 1; /* until uv_accept has run */
  kx_conn *c = calloc(1, sizeof *c);
  if (c == NULL)
    return UV_ENOMEM;
  c->set = set;
  c->refs = 1;
  int rc = listener->type == UV_TCP ? uv_tcp_init(set->loop, &c->u.tcp)
                                    : uv_pipe_init(set->loop, &c->u.pipe, 0);
  if (rc != 0) {
    free(c);
    return rc;
  }
  *pending = 0; /* whatever uv_accept returns, the connection is off the listener */
  c->u.handle.data = c;
  set->n_alive++;
  /* on the set's list before any close, which unlinks it */
  c->next = set->head;
  if (set->head != NULL)
    set->head->prev = c;
  set->head = c;
  kx_decoder_init(&c->dec, set->cfg->max_header, set->cfg->max_payload);
  kx_decoder_header_first(&c->dec);
  if (uv_timer_init(set->loop, &c->timer) == 0) {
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
  static uint64_t next_id;        /* the loop thread's */
  c->id = ++next_id;
  kx_conn_peer(c, c->peer, sizeof c->peer);
  kx_reqlog_conn(c, 1);
  if (listener->type == UV_TCP && set->tls_ctx != NULL) {
    /* over the cap a TLS client is not worth a handshake: closed unanswered, so a
     * handshake flood costs no more than --max-connections handshakes */
    if (busy || (rc = kx_tls_attach(c, set->tls_ctx)) != 0) {
      kx_conn_close(c);
      return busy ? 0 : rc;
    }
  }
  if (busy) {
    kx_slot *s = kx_slot_new(c);
    if (s == NULL) {
      kx_conn_close(c);
      return UV_ENOMEM;
    }
    kx_error err;
    kx_fail(&err, KX_E_BUSY, "too many connections (limit %d)", set->cfg->max_connections);
    kx_slot_close_after(s);
    kx_slot_set_error(s, NULL, &err);
    kx_conn_flush(c);
    return 0;
  }
  c->rbuf = malloc(KX_READ_BUFFER); /* only a served connection reads requests */
  c->rbuf_size = KX_READ_BUFFER;
  if (c->rbuf == NULL) {
    kx_conn_close(c);
    return UV_ENOMEM;
  }
  c->counted = 1;
  set->n_served++;
  atomic_fetch_add(&set->stats->connections, 1);
  kx_conn_update(c);
  return 0;
}
