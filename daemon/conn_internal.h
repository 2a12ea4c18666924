/* What conn.c (socket I/O, a connection's lifetime), conn_reply.c (the reply queue, the
 * writes, the lingering close), dispatch.c (judging requests, the pool, the replies' JSON),
 * timeouts.c (idle, frame and write timeouts), tls.c (the TLS layer under the stream) and
 * reqlog.c (a request's log line and metrics) share about one connection: its struct, a
 * request's slot in its reply order, and the functions each of them calls in another.
 * conn, conn_reply, dispatch, timeouts and tls are one unit and call each other; reqlog
 * only reads. Only those files include it. */
#ifndef KX_CONN_INTERNAL_H
#define KX_CONN_INTERNAL_H

#include <stdatomic.h>
#include <stdint.h>
#include <uv.h>

#include "budget.h"
#include "conn.h"
#include "request.h"
#include "kxp.h"
#include "pool.h"
#include "tls.h"

typedef struct kx_slot kx_slot;

struct kx_conn {
  kx_conn_set *set;
  uint64_t id;           /* 1, 2, ... in the order accepted, for log lines */
  char peer[80];         /* kx_conn_peer's text, taken at accept */
  char client_cert[256]; /* the client certificate's subject (tls.c), "" for none */
  union {
    uv_handle_t handle;
    uv_stream_t stream;
    uv_pipe_t pipe;
    uv_tcp_t tcp;
  } u;
  kx_tls *tls;          /* TLS on a TCP connection (tls.h); NULL: plaintext */
  kx_conn *prev, *next; /* the set's list */
  kx_budget_waiter bw;  /* queued (bw.queued): reading paused at a judged export header */
  kx_decoder dec;       /* header-first mode */
  kx_slot *rx;          /* the admitted export whose payload is being received */
  uint8_t *rbuf;        /* for everything but payloads; a smaller one to drop input into */
  size_t rbuf_size;     /* KX_READ_BUFFER for a served connection */
  size_t roff, rlen;    /* unprocessed bytes left in rbuf while paused */
  kx_slot *head, *tail; /* replies not yet handed to uv_write, in request order */
  int n_slots;
  int writes;           /* uv_write requests in flight */
  uint64_t reply_bytes; /* reply memory (bytes + write request) done or in flight, not yet
                         * written */
  int refs; /* 1 for the handle, 1 for the timer, 1 for TLS's handle, 1 per job in the pool */
  int reading;
  int processing;     /* inside process_input (no re-entry) */
  int closing;        /* uv_close called */
  int fatal;          /* frame error or last reply queued: read no more */
  int sent_last;      /* the last reply (close_after) went to uv_write: write no more */
  int eof;            /* the peer closed its side */
  int deaf;           /* a reply could not be written: the rest are dropped, the requests
                       * already sent are still read and exported */
  int counted;        /* counts against max_connections (not a `busy` reject) */
  int lingering;      /* last reply written: dropping input until the peer closes */
  uint64_t discarded; /* bytes dropped while lingering */
  uv_shutdown_t shutdown_req;
  uv_timer_t timer;      /* idle and frame timeouts (timeouts.c), then the lingering close */
  int timer_open;        /* timer is initialised and holds a ref */
  uint64_t bytes_read;   /* received on this connection so far */
  uint64_t owed_until;   /* at shutdown: frames starting before this byte are answered */
  uint64_t bytes_queued; /* reply bytes handed to uv_write so far */

  /* timeouts.c's clocks */
  uint64_t timer_due; /* loop time (ms) the watch timer is set for; 0: not set */
  /* --idle-timeout: since when (loop ms) the connection has had nothing in flight and
   * received nothing */
  int was_idle;
  uint64_t idle_since;
  /* --frame-timeout: the current frame's clock runs only while the daemon reads the
   * connection, so time it spent paused (backpressure, budget) is not the client's */
  int frame_on, frame_running;
  uint64_t frame_seq;   /* dec.frames when this frame's clock started */
  uint64_t frame_used;  /* ms used before the current running stretch */
  uint64_t frame_since; /* loop ms the current running stretch began */
  /* --frame-timeout came while the frame's next bytes already waited in the kernel: the
   * deadline was put off once, so the loop reads them first */
  int frame_grace;
  /* --idle-timeout for replies the client does not read: libuv still holds unwritten reply
   * bytes and the kernel has taken none of them since wstall_since (loop ms) */
  int wstall_on;
  uint64_t wstall_mark; /* bytes_queued minus libuv's unwritten bytes at wstall_since */
  uint64_t wstall_since;
};

/* One request frame's place in its connection's reply order: created as soon as the
 * frame's header is complete, filled at once (ping, stats, errors) or when its export
 * comes back from the pool. */
struct kx_slot {
  kx_slot *next;
  kx_conn *conn;
  int done;
  int close_after; /* the connection closes once this reply is written */
  uint8_t *buf;    /* the reply frame */
  size_t len;
  uint64_t t0;       /* uv_hrtime() when the frame was complete */
  uint64_t t_header; /* uv_hrtime() when the slot was made (its header had arrived) */
  uint64_t bytes_in; /* the request frame's size */
  int failed;        /* the reply is an error: err holds it */
  int finished;      /* logged and counted (reqlog.c) */
  uint64_t inflight; /* bytes of the --max-inflight budget this slot holds */
  /* export only */
  kx_pool_job job;
  kx_frame frame;
  kx_request req;
  kx_job_result res;
  kx_error err;
  int rc;
  int ran;              /* the export came back from the pool with rc */
  atomic_int cancelled; /* set by the loop when shutdown's grace ends, read by the worker */
};

/* ---- conn_reply.c -------------------------------------------------------- */

/* A new slot at the tail of c's reply order; NULL when out of memory. */
kx_slot *kx_slot_new(kx_conn *c);
/* The slot's payload memory is gone (or never came): its budget goes back. */
void kx_slot_release(kx_slot *s);
/* Frees a slot off the reply order (its request logged as dropped if it had no reply). */
void kx_slot_free(kx_slot *s);
/* This reply is the connection's last: read nothing more, close once it is written. */
void kx_slot_close_after(kx_slot *s);
/* The slot's reply frame was built into buf/len with result rc (0, or -1 and buf NULL). */
void kx_slot_set_reply(kx_slot *s, int rc);
/* An error reply (counted in the errors counter). */
void kx_slot_set_error(kx_slot *s, const char *id, const kx_error *err);
/* The request's id, or NULL when it had none (or its header was refused before it). */
const char *kx_slot_id(const kx_slot *s);

/* Hands every finished reply at the head of the reply order to libuv. */
void kx_conn_flush(kx_conn *c);
/* A reply could not be written: drop the rest, keep reading and exporting (conn_reply.c). */
void kx_conn_deaf(kx_conn *c);
/* The last reply has been written: close, at once or after lingering (conn_reply.c says
 * why). */
void kx_conn_linger(kx_conn *c);

/* ---- conn.c -------------------------------------------------------------- */

/* Re-evaluates reading, pausing, closing and the timers after anything changed. */
void kx_conn_update(kx_conn *c);
/* Drops a reference (the handle's, the timer's or a job's); the last one frees c. */
void kx_conn_unref(kx_conn *c);
/* Closes c now. A request fully received is still exported; only its reply is dropped. */
void kx_conn_close(kx_conn *c);
/* An error that ends the connection: answered without an id after the replies owed. */
void kx_conn_fail_frame(kx_conn *c, const kx_error *err);
/* Nothing queued, in flight, partly received or kept back in rbuf. */
int kx_conn_idle(const kx_conn *c);
/* Bytes the kernel holds for c that the loop has not read yet. */
int kx_conn_input_queued(const kx_conn *c);
/* "unix:uid=U,pid=P", or "tcp:" and the peer's address, for log lines. */
void kx_conn_peer(const kx_conn *c, char *out, size_t cap);

/* ---- reqlog.c ------------------------------------------------------------ */

/* The request's end (reply set, or dropped with its connection): its log line at info and
 * its metrics. Once per slot; later calls do nothing. */
void kx_reqlog_finish(kx_slot *s);
/* A connection opened (opened 1) or closed: a debug line and the metrics' counts. */
void kx_reqlog_conn(kx_conn *c, int opened);

#endif
