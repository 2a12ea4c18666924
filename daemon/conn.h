/* One client connection (Unix pipe or TCP): the KXP1 decoder fed from the socket,
 * requests parsed on the loop thread, exports handed to the pool, replies sent strictly
 * in request order, and backpressure (reading stops while too much is outstanding). */
#ifndef KX_CONN_H
#define KX_CONN_H

#include <stdint.h>
#include <uv.h>

#include "kxp.h"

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
  kx_decoder dec;
  uint8_t *rbuf;        /* for everything but payloads; a smaller one to drop input into */
  size_t rbuf_size;     /* KX_READ_BUFFER for a served connection */
  size_t roff, rlen;    /* unprocessed bytes left in rbuf while paused */
  kx_slot *head, *tail; /* replies not yet handed to uv_write, in request order */
  int n_slots;
  int writes;           /* uv_write requests in flight */
  uint64_t reply_bytes; /* reply bytes done or in flight, not yet written */
  int refs;             /* 1 for the handle, 1 for linger_timer, 1 per job in the pool */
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
  uv_timer_t linger_timer;
  int timer_open;       /* linger_timer is initialised and holds a ref */
  uint64_t bytes_read;   /* received on this connection so far */
  uint64_t owed_until;   /* at shutdown: frames starting before this byte are answered */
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

#endif
