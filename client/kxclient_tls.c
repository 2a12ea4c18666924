/* The client's TLS over memory BIOs; see kxclient_tls.h. */
#include "kxclient_tls.h"

#include <arpa/inet.h>
#include <errno.h>
#include <limits.h>
#include <openssl/err.h>
#include <openssl/ssl.h>
#include <openssl/x509v3.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#define KXC_TLS_CHUNK 65536 /* plaintext encrypted per send: bounds the ciphertext held */
#define KXC_TLS_READ 32768  /* ciphertext per recv */

struct kxc_tls {
  SSL_CTX *ctx;
  SSL *ssl;
  BIO *rbio, *wbio;
  uint8_t *out; /* ciphertext not yet sent: out[off..len) */
  size_t off, len, cap;
  int eof; /* the socket ended */
  char why[256];
};

static const char *take_reason(kxc_tls *t) {
  unsigned long e = ERR_peek_last_error();
  if (e != 0)
    ERR_error_string_n(e, t->why, sizeof t->why);
  else if (t->why[0] == '\0')
    snprintf(t->why, sizeof t->why, "the connection ended");
  ERR_clear_error();
  return t->why;
}

/* ---- the socket side ----------------------------------------------------------- */

/* Moves what OpenSSL wrote into the out buffer. Returns 0 or -1 (out of memory). */
static int collect(kxc_tls *t) {
  size_t n = BIO_ctrl_pending(t->wbio);
  if (n == 0)
    return 0;
  if (t->off == t->len)
    t->off = t->len = 0;
  if (t->len + n > t->cap) {
    size_t cap = t->len + n;
    uint8_t *p = realloc(t->out, cap);
    if (p == NULL)
      return -1;
    t->out = p;
    t->cap = cap;
  }
  int got = BIO_read(t->wbio, t->out + t->len, (int)n);
  if (got > 0)
    t->len += (size_t)got;
  return 0;
}

/* Sends what it can of the out buffer. Returns 0 when it is empty, else -1 with errno. */
static int push_out(kxc_tls *t, int fd) {
  while (t->off < t->len) {
    ssize_t n = send(fd, t->out + t->off, t->len - t->off, MSG_NOSIGNAL | MSG_DONTWAIT);
    if (n < 0) {
      if (errno == EINTR)
        continue;
      return -1;
    }
    t->off += (size_t)n;
  }
  return 0;
}

/* One recv into rbio. Returns 1 (bytes added), 0 (end of stream) or -1 with errno. */
static int pull_in(kxc_tls *t, int fd) {
  char buf[KXC_TLS_READ];
  for (;;) {
    ssize_t n = recv(fd, buf, sizeof buf, MSG_DONTWAIT);
    if (n < 0 && errno == EINTR)
      continue;
    if (n < 0)
      return -1;
    if (n == 0) {
      t->eof = 1;
      return 0;
    }
    BIO_write(t->rbio, buf, (int)n);
    return 1;
  }
}

/* ---- the handshake --------------------------------------------------------------- */

static int64_t now_ms(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (int64_t)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

/* What the daemon's certificate must name: an IP literal as an address, else a DNS name
 * (also sent as SNI). */
static int set_name(SSL *ssl, const char *name) {
  unsigned char ip[16];
  if (inet_pton(AF_INET, name, ip) == 1 || inet_pton(AF_INET6, name, ip) == 1)
    return X509_VERIFY_PARAM_set1_ip_asc(SSL_get0_param(ssl), name) == 1 ? 0 : -1;
  if (SSL_set_tlsext_host_name(ssl, name) != 1 || SSL_set1_host(ssl, name) != 1)
    return -1;
  return 0;
}

/* A file the caller named that cannot be read: said before OpenSSL's "system lib". */
static int unreadable(const char *what, const char *path, kx_error *err) {
  if (path == NULL || access(path, R_OK) == 0)
    return 0;
  return kx_fail(err, KX_E_IO_ERROR, "%s %s: %s", what, path, strerror(errno));
}

int kxc_tls_check_files(const kx_client_tls *o, kx_error *err) {
  if (o == NULL)
    return 0;
  if (unreadable("tls-ca", o->ca_file, err) < 0 || unreadable("tls-cert", o->cert_file, err) < 0 ||
      unreadable("tls-key", o->key_file, err) < 0)
    return -1;
  return 0;
}

static int make_ctx(kxc_tls *t, const kx_client_tls *o, const char *peer, kx_error *err) {
  if (kxc_tls_check_files(o, err) < 0)
    return -1;
  t->ctx = SSL_CTX_new(TLS_client_method());
  if (t->ctx == NULL)
    return kx_fail(err, KX_E_INTERNAL, "tls %s: out of memory", peer);
  SSL_CTX_set_min_proto_version(t->ctx, TLS1_2_VERSION);
  SSL_CTX_set_verify(t->ctx, SSL_VERIFY_PEER, NULL);
  int ok = o->ca_file != NULL ? SSL_CTX_load_verify_locations(t->ctx, o->ca_file, NULL)
                              : SSL_CTX_set_default_verify_paths(t->ctx);
  if (ok != 1)
    return kx_fail(err, KX_E_IO_ERROR, "tls-ca %s: %s",
                   o->ca_file != NULL ? o->ca_file : "(the system's CA store)", take_reason(t));
  if (o->cert_file == NULL)
    return o->key_file == NULL
               ? 0
               : kx_fail(err, KX_E_BAD_REQUEST, "tls-key %s: give the certificate too (tls-cert)",
                         o->key_file);
  const char *key = o->key_file != NULL ? o->key_file : o->cert_file;
  if (SSL_CTX_use_certificate_chain_file(t->ctx, o->cert_file) != 1)
    return kx_fail(err, KX_E_IO_ERROR, "tls-cert %s: %s", o->cert_file, take_reason(t));
  if (SSL_CTX_use_PrivateKey_file(t->ctx, key, SSL_FILETYPE_PEM) != 1 ||
      SSL_CTX_check_private_key(t->ctx) != 1)
    return kx_fail(err, KX_E_IO_ERROR, "tls-key %s: %s", key, take_reason(t));
  return 0;
}

/* Why a handshake failed, with what to check. */
static int fail_handshake(kxc_tls *t, const char *peer, int timed_out, int timeout_ms,
                          kx_error *err) {
  if (timed_out)
    return kx_fail(err, KX_E_IO_ERROR, "tls %s: handshake timed out after %d ms", peer, timeout_ms);
  long v = SSL_get_verify_result(t->ssl);
  if (v != X509_V_OK)
    return kx_fail(err, KX_E_IO_ERROR,
                   "tls %s: the daemon's certificate was refused: %s (check --tls-ca and the "
                   "name connected to)",
                   peer, X509_verify_cert_error_string(v));
  take_reason(t);
  if (t->eof)
    return kx_fail(err, KX_E_IO_ERROR,
                   "tls %s: the daemon closed the connection during the handshake (is it "
                   "listening with --tls-cert?)",
                   peer);
  return kx_fail(err, KX_E_IO_ERROR, "tls %s: handshake failed: %s", peer, t->why);
}

static int handshake(kxc_tls *t, int fd, int timeout_ms, const char *peer, kx_error *err) {
  int64_t deadline = timeout_ms > 0 ? now_ms() + timeout_ms : 0;
  for (;;) {
    int r = SSL_do_handshake(t->ssl);
    int e = r == 1 ? SSL_ERROR_NONE : SSL_get_error(t->ssl, r);
    if (collect(t) < 0)
      return kx_fail(err, KX_E_INTERNAL, "tls %s: out of memory", peer);
    short events = 0;
    if (push_out(t, fd) < 0) {
      if (errno != EAGAIN && errno != EWOULDBLOCK)
        return kx_fail(err, KX_E_IO_ERROR, "tls %s: %s", peer, strerror(errno));
      events |= POLLOUT;
    }
    if (r == 1 && events == 0)
      return 0;
    if (r != 1 && e != SSL_ERROR_WANT_READ)
      return fail_handshake(t, peer, 0, timeout_ms, err);
    if (r != 1) {
      int got = pull_in(t, fd);
      if (got > 0)
        continue;
      if (got == 0 || (errno != EAGAIN && errno != EWOULDBLOCK))
        return fail_handshake(t, peer, 0, timeout_ms, err);
      events |= POLLIN;
    }
    int left = -1;
    if (timeout_ms > 0) {
      int64_t l = deadline - now_ms();
      if (l <= 0)
        return fail_handshake(t, peer, 1, timeout_ms, err);
      left = (int)l;
    }
    struct pollfd p = {.fd = fd, .events = events};
    if (poll(&p, 1, left) == 0)
      return fail_handshake(t, peer, 1, timeout_ms, err);
  }
}

int kxc_tls_connect(int fd, const char *host, const kx_client_tls *opts, int timeout_ms,
                    const char *peer, kxc_tls **out, kx_error *err) {
  *out = NULL;
  static const kx_client_tls none;
  const kx_client_tls *o = opts != NULL ? opts : &none;
  kxc_tls *t = calloc(1, sizeof *t);
  if (t == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  if (make_ctx(t, o, peer, err) < 0) {
    kxc_tls_free(t);
    return -1;
  }
  t->ssl = SSL_new(t->ctx);
  t->rbio = BIO_new(BIO_s_mem());
  t->wbio = BIO_new(BIO_s_mem());
  if (t->ssl == NULL || t->rbio == NULL || t->wbio == NULL) {
    BIO_free(t->rbio);
    BIO_free(t->wbio);
    kxc_tls_free(t);
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  }
  BIO_set_mem_eof_return(t->rbio, -1);
  SSL_set_bio(t->ssl, t->rbio, t->wbio);
  SSL_set_connect_state(t->ssl);
  const char *name = o->server_name != NULL ? o->server_name : host;
  if (set_name(t->ssl, name) < 0) {
    kxc_tls_free(t);
    return kx_fail(err, KX_E_BAD_REQUEST, "tls %s: cannot verify the name \"%s\"", peer, name);
  }
  if (handshake(t, fd, timeout_ms, peer, err) < 0) {
    kxc_tls_free(t);
    return -1;
  }
  *out = t;
  return 0;
}

void kxc_tls_free(kxc_tls *t) {
  if (t == NULL)
    return;
  SSL_free(t->ssl); /* and its BIOs */
  SSL_CTX_free(t->ctx);
  free(t->out);
  free(t);
  ERR_clear_error();
}

/* ---- data ------------------------------------------------------------------------ */

ssize_t kxc_tls_sendmsg(kxc_tls *t, int fd, const struct iovec *iov, int iovcnt) {
  if (push_out(t, fd) < 0)
    return -1;
  size_t taken = 0;
  for (int i = 0; i < iovcnt && taken < KXC_TLS_CHUNK; i++) {
    size_t n = iov[i].iov_len;
    if (n > KXC_TLS_CHUNK - taken)
      n = KXC_TLS_CHUNK - taken;
    if (n == 0)
      continue;
    if (SSL_write(t->ssl, iov[i].iov_base, (int)n) != (int)n) {
      take_reason(t);
      errno = EPROTO;
      return -1;
    }
    taken += n;
    if (n < iov[i].iov_len)
      break;
  }
  if (collect(t) < 0) {
    errno = ENOMEM;
    return -1;
  }
  if (push_out(t, fd) < 0 && errno != EAGAIN && errno != EWOULDBLOCK && taken == 0)
    return -1; /* a failure after taking bytes shows at the next call */
  return (ssize_t)taken;
}

size_t kxc_tls_unsent(const kxc_tls *t) { return t->len - t->off; }

ssize_t kxc_tls_recv(kxc_tls *t, int fd, void *buf, size_t cap) {
  for (;;) {
    int n = SSL_read(t->ssl, buf, cap > INT_MAX ? INT_MAX : (int)cap);
    int e = n > 0 ? SSL_ERROR_NONE : SSL_get_error(t->ssl, n);
    if (collect(t) == 0)
      push_out(t, fd); /* a key update's answer, best effort */
    if (e == SSL_ERROR_NONE)
      return n;
    if (e == SSL_ERROR_ZERO_RETURN)
      return 0;
    if (e != SSL_ERROR_WANT_READ) {
      take_reason(t);
      errno = EPROTO;
      return -1;
    }
    if (t->eof)
      return 0; /* closed without close_notify: the end, as on TCP */
    int got = pull_in(t, fd);
    if (got < 0)
      return -1;
  }
}

int kxc_tls_pending(const kxc_tls *t) {
  return SSL_pending(t->ssl) > 0 || BIO_ctrl_pending(t->rbio) > 0;
}

const char *kxc_tls_why(const kxc_tls *t) { return t->why; }
