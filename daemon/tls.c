/* A connection's TLS layer on its libuv stream; see tls.h. Ciphertext is read from the
 * socket only while the handshake runs or conn.c reads (at most one read buffer's worth
 * then waits in the memory BIO), so a paused connection stops the client as on plain TCP.
 * Plaintext left in the layer when conn.c starts reading again is delivered from an idle
 * handle on the next loop iteration, as libuv delivers what waits in the kernel. */
#include "tls.h"

#include <limits.h>
#include <openssl/err.h>
#include <openssl/ssl.h>
#include <openssl/x509.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>

#include "conn_internal.h"
#include "log.h"

#define KX_TLS_READ 32768    /* ciphertext per socket read: two full records */
#define KX_TLS_SUBJECT 256   /* a client certificate's subject, for the log line */
#define KX_TLS_DELIVER 65536 /* the size conn.c's alloc callback is offered */

struct kx_tls {
  kx_conn *conn;
  SSL *ssl;
  BIO *rbio;      /* ciphertext from the socket, read by OpenSSL */
  BIO *wbio;      /* ciphertext written by OpenSSL, for the socket */
  uv_idle_t idle; /* delivers buffered plaintext after kx_io_read_start */
  uv_alloc_cb alloc_cb;
  uv_read_cb read_cb;
  int want_read;   /* conn.c reads (between kx_io_read_start and kx_io_read_stop) */
  int raw_reading; /* the socket is being read */
  int hs_done;
  int raw_end; /* the socket gave end of stream or an error: raw_status */
  ssize_t raw_status;
  int end_given; /* end of stream or an error went to conn.c */
  int closing;
  uint64_t bytes_in;
  char subject[KX_TLS_SUBJECT]; /* "" when the client sent no certificate */
  char cbuf[KX_TLS_READ];
};

/* Ciphertext handed to uv_write; the plaintext write it carries (orig), if any, is
 * completed with it. */
typedef struct raw_write {
  uv_write_t req;
  uv_write_t *orig;
  uv_write_cb cb;
  char data[];
} raw_write;

static void tls_pump(kx_tls *t);
static void on_idle(uv_idle_t *h);

/* OpenSSL's first queued error, for messages ("certificate verify failed"). */
static const char *ssl_reason(char *buf, size_t cap) {
  unsigned long e = ERR_get_error();
  if (e == 0)
    snprintf(buf, cap, "the connection ended");
  else
    ERR_error_string_n(e, buf, cap);
  ERR_clear_error();
  return buf;
}

/* ---- writing -------------------------------------------------------------- */

static void on_raw_written(uv_write_t *req, int status) {
  raw_write *w = req->data;
  uv_write_t *orig = w->orig;
  uv_write_cb cb = w->cb;
  free(w);
  if (cb != NULL)
    cb(orig, status);
}

/* Everything OpenSSL wrote into wbio goes to uv_write as one buffer, which completes orig
 * (when given) once the kernel has it. Returns 0 or a libuv error. */
static int tls_flush(kx_tls *t, uv_write_t *orig, uv_write_cb cb) {
  size_t n = BIO_ctrl_pending(t->wbio);
  if (n == 0 || n > INT_MAX)
    return n == 0 ? 0 : UV_E2BIG;
  raw_write *w = malloc(sizeof *w + n);
  if (w == NULL)
    return UV_ENOMEM;
  int got = BIO_read(t->wbio, w->data, (int)n);
  if (got <= 0) {
    free(w);
    return UV_EPROTO;
  }
  w->req.data = w;
  w->orig = orig;
  w->cb = cb;
  uv_buf_t b = uv_buf_init(w->data, (unsigned)got);
  int rc = uv_write(&w->req, &t->conn->u.stream, &b, 1, on_raw_written);
  if (rc < 0)
    free(w);
  return rc;
}

/* A failed handshake's alert, written now if the socket takes it: the connection closes
 * at once, which would cancel a queued write. */
static void tls_flush_now(kx_tls *t) {
  char buf[512];
  int n = BIO_read(t->wbio, buf, sizeof buf);
  if (n > 0) {
    uv_buf_t b = uv_buf_init(buf, (unsigned)n);
    uv_try_write(&t->conn->u.stream, &b, 1);
  }
}

/* ---- reading -------------------------------------------------------------- */

static void on_raw_alloc(uv_handle_t *h, size_t suggested, uv_buf_t *buf) {
  (void)suggested;
  kx_tls *t = ((kx_conn *)h->data)->tls;
  *buf = uv_buf_init(t->cbuf, sizeof t->cbuf);
}

static void on_raw_read(uv_stream_t *st, ssize_t nread, const uv_buf_t *buf) {
  kx_tls *t = ((kx_conn *)st->data)->tls;
  if (nread == 0)
    return;
  if (nread < 0) {
    t->raw_end = 1;
    t->raw_status = nread;
  } else if (BIO_write(t->rbio, buf->base, (int)nread) != (int)nread) {
    t->raw_end = 1; /* out of memory */
    t->raw_status = UV_ENOMEM;
  } else {
    t->bytes_in += (uint64_t)nread;
  }
  tls_pump(t);
}

/* The socket is read while the handshake runs, or while conn.c reads. */
static void tls_update_raw(kx_tls *t) {
  int want = !t->closing && !t->raw_end && !t->end_given && (!t->hs_done || t->want_read);
  kx_conn *c = t->conn;
  if (want && !t->raw_reading) {
    int rc = uv_read_start(&c->u.stream, on_raw_alloc, on_raw_read);
    if (rc == 0) {
      t->raw_reading = 1;
    } else {
      t->raw_end = 1;
      t->raw_status = rc;
      if (t->want_read)
        uv_idle_start(&t->idle, on_idle); /* conn.c hears of it */
    }
  } else if (!want && t->raw_reading) {
    uv_read_stop(&c->u.stream);
    t->raw_reading = 0;
  }
}

/* Something conn.c has not read: plaintext, ciphertext, or the end of the stream. */
static int tls_deliverable(const kx_tls *t) {
  if (!t->hs_done || t->end_given)
    return 0;
  return SSL_pending(t->ssl) > 0 || BIO_ctrl_pending(t->rbio) > 0 || t->raw_end;
}

/* The client certificate's subject, RFC 2253 ("CN=gen1,O=Studio"). */
static void take_subject(kx_tls *t) {
  X509 *peer = SSL_get1_peer_certificate(t->ssl);
  if (peer == NULL)
    return;
  BIO *b = BIO_new(BIO_s_mem());
  if (b != NULL && X509_NAME_print_ex(b, X509_get_subject_name(peer), 0, XN_FLAG_RFC2253) >= 0) {
    int n = BIO_read(b, t->subject, sizeof t->subject - 1);
    t->subject[n > 0 ? n : 0] = '\0';
  }
  BIO_free(b);
  X509_free(peer);
}

/* Runs the handshake on what has arrived. Returns 1 once it is done, 0 while it needs more,
 * -1 when it failed (the connection is then closing). */
static int tls_handshake(kx_tls *t) {
  kx_conn *c = t->conn;
  int r = SSL_do_handshake(t->ssl);
  int e = r == 1 ? SSL_ERROR_NONE : SSL_get_error(t->ssl, r);
  if ((r == 1 || (e == SSL_ERROR_WANT_READ && !t->raw_end)) && tls_flush(t, NULL, NULL) == 0) {
    if (r != 1)
      return 0;
    t->hs_done = 1;
    take_subject(t);
    snprintf(c->client_cert, sizeof c->client_cert, "%s", t->subject); /* for the log line */
    kx_log_debug("connection %s: TLS %s %s%s%s", c->peer, SSL_get_version(t->ssl),
                 SSL_get_cipher_name(t->ssl), t->subject[0] ? ", client " : "", t->subject);
    kx_conn_update(c); /* the handshake's clock stops (timeouts.c) */
    return c->closing ? -1 : 1;
  }
  char why[256];
  if (e == SSL_ERROR_WANT_READ || e == SSL_ERROR_SYSCALL)
    snprintf(why, sizeof why, "the client closed the connection");
  else
    ssl_reason(why, sizeof why);
  long v = SSL_get_verify_result(t->ssl);
  kx_log_info("connection %s: TLS handshake failed: %s%s%s; closing it", c->peer, why,
              v != X509_V_OK ? ": client certificate: " : "",
              v != X509_V_OK ? X509_verify_cert_error_string(v) : "");
  tls_flush_now(t);
  ERR_clear_error();
  atomic_fetch_add(&c->set->stats->tls_failures, 1);
  kx_conn_close(c);
  return -1;
}

/* Feeds conn.c what the layer can decrypt, while it reads. */
static void tls_pump(kx_tls *t) {
  kx_conn *c = t->conn;
  if (t->closing || (!t->hs_done && tls_handshake(t) <= 0))
    return;
  while (t->want_read && !t->closing && tls_deliverable(t)) {
    uv_buf_t b;
    t->alloc_cb(&c->u.handle, KX_TLS_DELIVER, &b);
    int n = SSL_read(t->ssl, b.base, b.len > INT_MAX ? INT_MAX : (int)b.len);
    int e = n > 0 ? SSL_ERROR_NONE : SSL_get_error(t->ssl, n);
    if (tls_flush(t, NULL, NULL) != 0 && n > 0)
      e = SSL_ERROR_SSL;
    if (e == SSL_ERROR_NONE) {
      t->read_cb(&c->u.stream, n, &b);
      continue;
    }
    if (e == SSL_ERROR_WANT_READ && !t->raw_end) {
      t->read_cb(&c->u.stream, 0, &b); /* the rest of a record is still on its way */
      break;
    }
    /* the end: close_notify, the socket's end or error, or a TLS error */
    ssize_t status = e == SSL_ERROR_ZERO_RETURN ? UV_EOF
                     : e == SSL_ERROR_WANT_READ ? t->raw_status
                                                : UV_EPROTO;
    if (status == UV_EPROTO) {
      char why[256];
      kx_log_debug("connection %s: TLS: %s", c->peer, ssl_reason(why, sizeof why));
    }
    ERR_clear_error();
    t->end_given = 1;
    t->read_cb(&c->u.stream, status, &b);
  }
  if (!t->closing)
    tls_update_raw(t);
}

static void on_idle(uv_idle_t *h) {
  kx_tls *t = ((kx_conn *)h->data)->tls;
  uv_idle_stop(h);
  tls_pump(t);
}

/* ---- the layer's life ------------------------------------------------------ */

int kx_tls_attach(kx_conn *c, void *ctx) {
  kx_tls *t = calloc(1, sizeof *t);
  if (t == NULL)
    return UV_ENOMEM;
  t->conn = c;
  t->ssl = SSL_new(ctx);
  t->rbio = BIO_new(BIO_s_mem());
  t->wbio = BIO_new(BIO_s_mem());
  if (t->ssl == NULL || t->rbio == NULL || t->wbio == NULL) {
    SSL_free(t->ssl);
    BIO_free(t->rbio);
    BIO_free(t->wbio);
    free(t);
    ERR_clear_error();
    return UV_ENOMEM;
  }
  BIO_set_mem_eof_return(t->rbio, -1); /* empty: "retry", not end of stream */
  SSL_set_bio(t->ssl, t->rbio, t->wbio);
  SSL_set_accept_state(t->ssl);
  int rc = uv_idle_init(c->set->loop, &t->idle);
  if (rc != 0) {
    SSL_free(t->ssl);
    free(t);
    return rc;
  }
  t->idle.data = c;
  c->refs++; /* the idle handle's */
  c->tls = t;
  tls_update_raw(t); /* the handshake starts with the client's first bytes */
  return 0;
}

static void on_idle_closed(uv_handle_t *h) { kx_conn_unref(h->data); }

void kx_tls_close(kx_conn *c) {
  kx_tls *t = c->tls;
  if (t == NULL || t->closing)
    return;
  t->closing = 1;
  uv_close((uv_handle_t *)&t->idle, on_idle_closed);
}

void kx_tls_free(kx_tls *t) {
  if (t == NULL)
    return;
  SSL_free(t->ssl); /* and its BIOs */
  free(t);
}

int kx_tls_handshaking(const kx_conn *c) { return c->tls != NULL && !c->tls->hs_done; }

size_t kx_tls_buffered(const kx_conn *c) {
  if (c->tls == NULL)
    return 0;
  return BIO_ctrl_pending(c->tls->rbio) + (size_t)SSL_pending(c->tls->ssl);
}


/* ---- the stream calls ------------------------------------------------------ */

int kx_io_read_start(kx_conn *c, uv_alloc_cb alloc_cb, uv_read_cb read_cb) {
  kx_tls *t = c->tls;
  if (t == NULL)
    return uv_read_start(&c->u.stream, alloc_cb, read_cb);
  t->alloc_cb = alloc_cb;
  t->read_cb = read_cb;
  t->want_read = 1;
  if (tls_deliverable(t))
    uv_idle_start(&t->idle, on_idle);
  tls_update_raw(t);
  return 0;
}

void kx_io_read_stop(kx_conn *c) {
  kx_tls *t = c->tls;
  if (t == NULL) {
    uv_read_stop(&c->u.stream);
    return;
  }
  t->want_read = 0;
  uv_idle_stop(&t->idle);
  tls_update_raw(t);
}

int kx_io_write(kx_conn *c, uv_write_t *req, const uv_buf_t *buf, uv_write_cb cb) {
  kx_tls *t = c->tls;
  if (t == NULL)
    return uv_write(req, &c->u.stream, buf, 1, cb);
  if (!t->hs_done || t->closing || buf->len == 0 || buf->len > INT_MAX)
    return UV_ENOTCONN;
  if (SSL_write(t->ssl, buf->base, (int)buf->len) != (int)buf->len) {
    ERR_clear_error();
    return UV_EPROTO;
  }
  return tls_flush(t, req, cb);
}

int kx_io_kernel_queued(const kx_conn *c) {
  int queued = 0;
  uv_os_fd_t fd;
  if (uv_fileno(&c->u.handle, &fd) != 0 || ioctl(fd, FIONREAD, &queued) != 0)
    return 0;
  return queued > 0 ? queued : 0;
}

uint64_t kx_io_bytes_in(const kx_conn *c) {
  return c->tls != NULL ? c->tls->bytes_in : c->bytes_read;
}

int kx_io_shutdown(kx_conn *c, uv_shutdown_t *req, uv_shutdown_cb cb) {
  kx_tls *t = c->tls;
  if (t != NULL && t->hs_done && !t->closing) {
    SSL_shutdown(t->ssl); /* close_notify, then the socket's write side */
    ERR_clear_error();
    tls_flush(t, NULL, NULL);
  }
  return uv_shutdown(req, &c->u.stream, cb);
}
