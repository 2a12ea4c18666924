/* A connection's timeouts; see timeouts.h. One timer serves all three: it is set for the
 * nearest deadline whenever anything changes (kx_timeouts_watch, from kx_conn_update). */
#include "timeouts.h"

#include <inttypes.h>

#include "log.h"
#include "stats.h"

static uint64_t to_ms(double s) { return (uint64_t)(s * 1000.0 + 0.5); }

/* Idle as --idle-timeout sees it. With --frame-timeout on, that governs a frame under way,
 * so such a connection is not idle. With it off, a frame under way does not count, or one
 * stray byte would keep a connection forever: what counts is work for it, requests queued,
 * running or answered but not yet written, and waiting for the --max-inflight budget (the
 * daemon's doing); the slot of an admitted export whose payload is being received is the
 * client's to complete. The clock is then reset by every byte received. */
static int idle_timed(const kx_conn *c) {
  if (c->set->cfg->frame_timeout_s > 0)
    return kx_conn_idle(c);
  int receiving = c->rx != NULL && !c->bw.queued;
  return !c->bw.queued && c->n_slots - receiving == 0 && c->writes == 0;
}

/* Replies are handed to libuv but some of their bytes are not in the kernel yet (its send
 * buffer is full: the client is not reading). *taken: the reply bytes the kernel has taken
 * so far, which grows only as the client reads. */
static int write_stalled(const kx_conn *c, uint64_t *taken) {
  size_t unwritten = uv_stream_get_write_queue_size(&c->u.stream);
  *taken = c->bytes_queued - unwritten;
  return c->writes > 0 && unwritten > 0;
}

static void on_timer(uv_timer_t *t);

void kx_timeouts_input(kx_conn *c) { c->idle_since = uv_now(c->set->loop); }

void kx_timeouts_watch(kx_conn *c) {
  if (c->closing || c->lingering || !c->timer_open || !c->counted)
    return;
  const kx_config *cfg = c->set->cfg;
  uint64_t now = uv_now(c->set->loop);
  /* a frame is under way from its first byte (leftover bytes in rbuf count) to its end;
   * a frame ending and the next starting between two looks shows in dec.frames */
  /* a TLS handshake counts as the first frame's start: a slow one is bounded the same way */
  int on = kx_decoder_partial(&c->dec) || c->roff < c->rlen || kx_tls_handshaking(c);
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
  int idle = idle_timed(c) && !c->eof && !c->fatal;
  if (idle && !c->was_idle)
    c->idle_since = now;
  c->was_idle = idle;
  /* replies libuv could not hand to the kernel: the clock restarts whenever the kernel takes
   * more of them (the client read some), whatever else the connection is doing */
  uint64_t taken;
  if (!write_stalled(c, &taken)) {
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
    uv_timer_start(&c->timer, on_timer, due > now ? due - now : 0, 0);
}

/* The frame under way did not complete in --frame-timeout seconds of reading: it is
 * dropped (its payload freed, its budget returned) and the connection closes after a
 * bad_frame reply, the request's own when its header had been judged. A frame whose request
 * was already answered (refused, or a ping or stats with a payload: the payload is being
 * dropped, and no export holds it as c->rx) gets no second reply: one reply per frame. */
static void frame_timeout(kx_conn *c) {
  const kx_config *cfg = c->set->cfg;
  char peer[80];
  kx_conn_peer(c, peer, sizeof peer);
  if (kx_tls_handshaking(c)) { /* nothing can be answered before the handshake */
    kx_log("connection %s: TLS handshake not complete within %g s (--frame-timeout); closing it",
           peer, cfg->frame_timeout_s);
    atomic_fetch_add(&c->set->stats->frame_timeouts, 1);
    kx_conn_close(c);
    return;
  }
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
            " bytes received",
            cfg->frame_timeout_s, got,
            KXP_PREFIX_LEN + (uint64_t)c->dec.cur.header_len + c->dec.cur.payload_len);
  kx_log("connection %s: %s; %s", peer, err.message,
         answered ? "its request was already answered; closing it without another reply"
                  : "closing it");
  atomic_fetch_add(&c->set->stats->frame_timeouts, 1);
  kx_slot *s = c->rx;
  c->rx = NULL;
  kx_decoder_reset(&c->dec);
  c->roff = c->rlen = 0;
  if (answered) {
    c->fatal = 1; /* read nothing more; kx_conn_update closes once the replies owed are out */
  } else if (s != NULL) {
    kx_slot_release(s);
    c->fatal = 1;
    kx_slot_close_after(s);
    kx_slot_set_error(s, kx_slot_id(s), &err);
    kx_conn_flush(c);
  } else {
    kx_conn_fail_frame(c, &err);
    kx_conn_flush(c);
  }
  kx_conn_update(c);
}

static void on_timer(uv_timer_t *t) {
  kx_conn *c = t->data;
  c->timer_due = 0;
  if (c->closing || c->lingering)
    return;
  const kx_config *cfg = c->set->cfg;
  uint64_t now = uv_now(c->set->loop);
  uint64_t taken;
  if (c->wstall_on && cfg->idle_timeout_s > 0 &&
      now - c->wstall_since >= to_ms(cfg->idle_timeout_s) && write_stalled(c, &taken) &&
      taken == c->wstall_mark) {
    /* it would hold its replies (up to max_reply_bytes) and a --max-connections place for
     * ever; exports it sent still run and commit, their replies are dropped */
    char peer[80];
    kx_conn_peer(c, peer, sizeof peer);
    kx_log("connection %s: replies not read for %g s (--idle-timeout), %zu bytes unsent; "
           "closing it",
           peer, cfg->idle_timeout_s, uv_stream_get_write_queue_size(&c->u.stream));
    atomic_fetch_add(&c->set->stats->idle_timeouts, 1);
    kx_conn_close(c);
    return;
  }
  if (c->frame_running && cfg->frame_timeout_s > 0 &&
      c->frame_used + (now - c->frame_since) >= to_ms(cfg->frame_timeout_s)) {
    if (!c->frame_grace && kx_conn_input_queued(c) > 0) {
      /* the loop runs timers before it polls, so bytes that came in time wait there, maybe
       * the frame's last: read them first (once per frame, so a steady trickle cannot
       * put the deadline off). Not 0 ms: libuv would run this timer again in this pass. */
      c->frame_grace = 1;
      c->timer_due = now + 1;
      uv_timer_start(&c->timer, on_timer, 1, 0);
      return;
    }
    frame_timeout(c);
    return;
  }
  if (c->was_idle && idle_timed(c) && cfg->idle_timeout_s > 0 &&
      now - c->idle_since >= to_ms(cfg->idle_timeout_s)) {
    /* bytes the kernel holds for it (the loop runs timers before it polls): a request is
     * waiting there, however late the loop; it is read in this iteration's poll */
    if (kx_conn_input_queued(c) > 0) {
      c->idle_since = now;
      kx_timeouts_watch(c);
      return;
    }
    char peer[80];
    kx_conn_peer(c, peer, sizeof peer);
    kx_log("connection %s: idle for %g s (--idle-timeout)%s; closing it", peer, cfg->idle_timeout_s,
           kx_conn_idle(c) ? "" : " inside a frame (--frame-timeout is off)");
    atomic_fetch_add(&c->set->stats->idle_timeouts, 1);
    kx_conn_close(c);
    return;
  }
  kx_timeouts_watch(c);
}
