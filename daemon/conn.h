/* One client connection (Unix pipe or TCP): the KXP1 decoder fed from the socket,
 * requests judged on the loop thread from their header before any payload memory is
 * taken, exports handed to the pool, replies sent strictly in request order, backpressure
 * (reading stops while too much is outstanding or the daemon's in-flight budget is full),
 * and the idle and frame (slow sender) timeouts. */
#ifndef KX_CONN_H
#define KX_CONN_H

#include <stdint.h>
#include <uv.h>

#include "kxp.h"
#include "request.h"

typedef struct kx_server kx_server;
typedef struct kx_slot kx_slot;
typedef struct kx_conn kx_conn;

struct kx_conn {
  kx_server *srv;
  union {
    uv_handle_t handle;
    uv_stream_t stream;
    uv_pipe_t pipe;
    uv_tcp_t tcp;
  } u;
  kx_conn *prev, *next; /* the server's list */
  kx_conn *wprev, *wnext; /* the server's queue of connections waiting for --max-inflight */
  int waiting;          /* in that queue: reading paused at a judged export header */
  uint64_t wait_need;   /* payload bytes it waits to reserve */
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
  int refs;             /* 1 for the handle, 1 for the timer, 1 per job in the pool */
  int reading;
  int processing;       /* inside process_input (no re-entry) */
  int closing;          /* uv_close called */
  int fatal;            /* frame error or last reply queued: read no more */
  int sent_last;        /* the last reply (close_after) went to uv_write: write no more */
  int eof;              /* the peer closed its side */
  int counted;          /* counts against max_connections (not a `busy` reject) */
  int lingering;        /* last reply written: dropping input until the peer closes */
  uint64_t discarded;   /* bytes dropped while lingering */
  uv_shutdown_t shutdown_req;
  uv_timer_t timer;     /* idle and frame timeouts, then the lingering close */
  int timer_open;       /* timer is initialised and holds a ref */
  uint64_t timer_due;   /* loop time (ms) the watch timer is set for; 0: not set */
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
  uint64_t bytes_read;   /* received on this connection so far */
  uint64_t owed_until;   /* at shutdown: frames starting before this byte are answered */
  /* --frame-timeout came while the frame's next bytes already waited in the kernel: the
   * deadline was put off once, so the loop reads them first */
  int frame_grace;
  /* --idle-timeout for replies the client does not read: libuv still holds unwritten reply
   * bytes and the kernel has taken none of them since wstall_since (loop ms) */
  uint64_t bytes_queued; /* reply bytes handed to uv_write so far */
  int wstall_on;
  uint64_t wstall_mark;  /* bytes_queued minus libuv's unwritten bytes at wstall_since */
  uint64_t wstall_since;
};

/* Accepts a pending connection of listener (pipe or tcp, per its type). With busy set
 * it is answered `busy` and closed. Returns 0 or a libuv error; *pending is set when the
 * error came before uv_accept (out of memory), so the connection still waits on the
 * listener and the caller must take it off (libuv stops watching a listener until then). */
int kx_conn_accept(kx_server *srv, uv_stream_t *listener, int busy, int *pending);
/* The server is shutting down: close now if idle, else once idle. */
void kx_conn_shutdown(kx_conn *c);
/* Close now. A request fully received is still exported (its files are committed); only
 * its reply is dropped. */
void kx_conn_close(kx_conn *c);
/* Shutdown's grace is over: exports of this connection not yet started are skipped. */
void kx_conn_cancel(kx_conn *c);
/* The server reserved c->wait_need bytes of the in-flight budget for it (it was waiting):
 * the payload is allocated and reading resumes. */
void kx_conn_budget_granted(kx_conn *c);
/* The settings changed (SIGHUP): re-evaluate pausing and re-arm the timeouts. */
void kx_conn_refresh(kx_conn *c);

#endif
