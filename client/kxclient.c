/* libkxclient: blocking KXP1 client over Unix or TCP sockets, or TLS (kxclient_tls.c).
 *
 * The socket is non-blocking underneath so that every wait (connect, write, read) goes
 * through poll() with the client's timeout; the caller still sees blocking calls. The
 * timeout bounds each wait for progress, not a whole transfer, so a large payload or a slow
 * export is fine as long as bytes keep moving. */
#include "kxclient.h"

#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

#include <cjson/cJSON.h>

#include "export_header.h"
#include "json_text.h"
#include "kxclient_tls.h"
#include "kxp.h"
#include "net.h"
#include "reply_parse.h"

/* Replies are small JSON objects; the stats reply and a big batch's path list are the
 * largest. Payloads are never expected in replies but are tolerated (and dropped). */
#define KXC_MAX_REPLY_HEADER (64u << 20)
#define KXC_MAX_REPLY_PAYLOAD (16u << 20)
#define KXC_READ_BUF 65536

struct kx_client {
  int fd;
  int timeout_ms;
  int peer_closed; /* the daemon closed while a request was being written */
  kxc_tls *tls;    /* NULL: plaintext */
  char *token;
  char peer[300]; /* "unix:/path" or "host:port", for messages */
  kx_decoder dec;
  size_t rpos, rlen; /* unread bytes of rbuf: replies may arrive several per read */
  uint8_t rbuf[KXC_READ_BUF];
};

/* ---- waiting ---------------------------------------------------------- */

static int64_t now_ms(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (int64_t)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

/* Waits for `events` on fd. Returns 1 when ready, 0 on timeout, -1 on a poll error. */
static int wait_fd(int fd, short events, int timeout_ms) {
  int64_t deadline = timeout_ms > 0 ? now_ms() + timeout_ms : 0;
  for (;;) {
    int left = -1;
    if (timeout_ms > 0) {
      int64_t l = deadline - now_ms();
      left = l < 0 ? 0 : (int)l;
    }
    struct pollfd p = {.fd = fd, .events = events};
    int rc = poll(&p, 1, left);
    if (rc > 0)
      return 1;
    if (rc == 0)
      return 0;
    if (errno != EINTR)
      return -1;
  }
}

/* ---- connecting ------------------------------------------------------- */

static kx_client *client_new(int fd, int timeout_ms, const char *peer) {
  kx_client *c = calloc(1, sizeof *c);
  if (c == NULL)
    return NULL;
  c->fd = fd;
  c->timeout_ms = timeout_ms;
  snprintf(c->peer, sizeof c->peer, "%s", peer);
  kx_decoder_init(&c->dec, KXC_MAX_REPLY_HEADER, KXC_MAX_REPLY_PAYLOAD);
  return c;
}

static const char *connect_hint(int e) {
  if (e == ECONNREFUSED)
    return " (is kimodo-exportd running and listening there?)";
  if (e == ENOENT)
    return " (no socket at that path; is kimodo-exportd running?)";
  if (e == EACCES)
    return " (check the socket's permissions)";
  return "";
}

/* Finishes a non-blocking connect. Returns 0, or -1 with errno set (ETIMEDOUT on timeout). */
static int finish_connect(int fd, int timeout_ms) {
  int w = wait_fd(fd, POLLOUT, timeout_ms);
  if (w == 0) {
    errno = ETIMEDOUT;
    return -1;
  }
  if (w < 0)
    return -1;
  int soerr = 0;
  socklen_t len = sizeof soerr;
  if (getsockopt(fd, SOL_SOCKET, SO_ERROR, &soerr, &len) < 0)
    return -1;
  if (soerr != 0) {
    errno = soerr;
    return -1;
  }
  return 0;
}

static int fail_connect(kx_error *err, const char *peer, int e, int timeout_ms) {
  if (e == ETIMEDOUT)
    return kx_fail(err, KX_E_IO_ERROR, "connect %s: timed out after %d ms", peer, timeout_ms);
  return kx_fail(err, KX_E_IO_ERROR, "connect %s: %s%s", peer, strerror(e), connect_hint(e));
}

int kx_client_connect_unix(const char *path, int timeout_ms, kx_client **out, kx_error *err) {
  *out = NULL;
  char peer[300];
  snprintf(peer, sizeof peer, "unix:%s", path ? path : "");
  struct sockaddr_un sa = {.sun_family = AF_UNIX};
  if (path == NULL || path[0] == '\0')
    return kx_fail(err, KX_E_BAD_REQUEST, "socket: the Unix socket path is empty");
  if (strlen(path) >= sizeof sa.sun_path)
    return kx_fail(err, KX_E_BAD_REQUEST, "socket: path is %zu bytes, the limit is %zu: %s",
                   strlen(path), sizeof sa.sun_path - 1, path);
  memcpy(sa.sun_path, path, strlen(path) + 1);

  int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
  if (fd < 0)
    return kx_fail(err, KX_E_IO_ERROR, "socket %s: %s", peer, strerror(errno));
  /* A Unix socket whose backlog is full answers EAGAIN instead of EINPROGRESS; retry
   * until the deadline rather than failing a client that merely arrived in a burst. */
  int64_t deadline = timeout_ms > 0 ? now_ms() + timeout_ms : 0;
  for (;;) {
    if (connect(fd, (struct sockaddr *)&sa, sizeof sa) == 0)
      break;
    int e = errno;
    if (e == EINTR)
      continue;
    if (e == EINPROGRESS) {
      if (finish_connect(fd, timeout_ms) == 0)
        break;
      e = errno;
    } else if (e == EAGAIN && (timeout_ms <= 0 || now_ms() < deadline)) {
      poll(NULL, 0, 10);
      continue;
    } else if (e == EAGAIN) {
      e = ETIMEDOUT;
    }
    close(fd);
    return fail_connect(err, peer, e, timeout_ms);
  }
  kx_client *c = client_new(fd, timeout_ms, peer);
  if (c == NULL) {
    close(fd);
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  }
  *out = c;
  return 0;
}

int kx_client_connect_tcp(const char *host, const char *port, int timeout_ms, kx_client **out,
                          kx_error *err) {
  *out = NULL;
  char peer[300];
  kx_net_join_host_port(host ? host : "", port ? port : "", peer, sizeof peer);
  if (host == NULL || host[0] == '\0' || port == NULL || port[0] == '\0')
    return kx_fail(err, KX_E_BAD_REQUEST, "tcp: expected HOST:PORT, got \"%s\"", peer);
  struct addrinfo hints = {.ai_family = AF_UNSPEC, .ai_socktype = SOCK_STREAM};
  struct addrinfo *res = NULL;
  int gai = getaddrinfo(host, port, &hints, &res);
  if (gai != 0)
    return kx_fail(err, KX_E_IO_ERROR, "resolve %s: %s", peer, gai_strerror(gai));

  int fd = -1, last = ECONNREFUSED;
  for (struct addrinfo *ai = res; ai != NULL; ai = ai->ai_next) {
    fd = socket(ai->ai_family, ai->ai_socktype | SOCK_CLOEXEC | SOCK_NONBLOCK, ai->ai_protocol);
    if (fd < 0) {
      last = errno;
      continue;
    }
    int rc = connect(fd, ai->ai_addr, ai->ai_addrlen);
    if (rc < 0 && errno == EINPROGRESS)
      rc = finish_connect(fd, timeout_ms);
    if (rc == 0)
      break;
    last = errno;
    close(fd);
    fd = -1;
  }
  freeaddrinfo(res);
  if (fd < 0)
    return fail_connect(err, peer, last, timeout_ms);
  /* Requests and replies are single frames; don't let Nagle hold back a reply's tail. */
  int one = 1;
  setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
  kx_client *c = client_new(fd, timeout_ms, peer);
  if (c == NULL) {
    close(fd);
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  }
  *out = c;
  return 0;
}

/* HOST:PORT as kx_client_connect_tcp or _tls take it. */
static int split_addr(const char *what, const char *hostport, char *host, size_t host_cap,
                      char *port, size_t port_cap, kx_error *err) {
  if (hostport == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: no address given", what);
  const char *why;
  if (kx_net_split_host_port(hostport, 0, host, host_cap, port, port_cap, &why) < 0)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: %s, got \"%s\"", what, why, hostport);
  return 0;
}

int kx_client_connect_tcp_addr(const char *hostport, int timeout_ms, kx_client **out,
                               kx_error *err) {
  *out = NULL;
  char host[256], port[64];
  if (split_addr("tcp", hostport, host, sizeof host, port, sizeof port, err) < 0)
    return -1;
  return kx_client_connect_tcp(host, port, timeout_ms, out, err);
}

int kx_client_connect_tls(const char *host, const char *port, const kx_client_tls *tls,
                          int timeout_ms, kx_client **out, kx_error *err) {
  *out = NULL;
  if (kxc_tls_check_files(tls, err) < 0 ||
      kx_client_connect_tcp(host, port, timeout_ms, out, err) < 0)
    return -1;
  kx_client *c = *out;
  if (kxc_tls_connect(c->fd, host, tls, timeout_ms, c->peer, &c->tls, err) < 0) {
    kx_client_close(c);
    *out = NULL;
    return -1;
  }
  return 0;
}

int kx_client_connect_tls_addr(const char *hostport, const kx_client_tls *tls, int timeout_ms,
                               kx_client **out, kx_error *err) {
  *out = NULL;
  char host[256], port[64];
  if (split_addr("tls", hostport, host, sizeof host, port, sizeof port, err) < 0)
    return -1;
  return kx_client_connect_tls(host, port, tls, timeout_ms, out, err);
}

int kx_client_connect_addr(const char *address, const kx_client_tls *tls, int timeout_ms,
                           kx_client **out, kx_error *err) {
  *out = NULL;
  if (address == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "address: none given");
  if (strncmp(address, "unix:", 5) == 0)
    return kx_client_connect_unix(address + 5, timeout_ms, out, err);
  if (strncmp(address, "tcp:", 4) == 0)
    return kx_client_connect_tcp_addr(address + 4, timeout_ms, out, err);
  if (strncmp(address, "tls:", 4) == 0)
    return kx_client_connect_tls_addr(address + 4, tls, timeout_ms, out, err);
  if (strchr(address, '/') != NULL)
    return kx_client_connect_unix(address, timeout_ms, out, err);
  return kx_fail(err, KX_E_BAD_REQUEST,
                 "address: expected unix:PATH, tcp:HOST:PORT or tls:HOST:PORT, got \"%s\"",
                 address);
}

int kx_client_is_tls(const kx_client *c) { return c->tls != NULL; }

void kx_client_close(kx_client *c) {
  if (c == NULL)
    return;
  kxc_tls_free(c->tls);
  if (c->fd >= 0)
    close(c->fd);
  kx_decoder_reset(&c->dec);
  free(c->token);
  free(c);
}

int kx_client_set_token(kx_client *c, const char *token, kx_error *err) {
  free(c->token);
  c->token = NULL;
  if (token == NULL)
    return 0;
  c->token = strdup(token);
  if (c->token == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  return 0;
}

void kx_client_set_timeout(kx_client *c, int timeout_ms) { c->timeout_ms = timeout_ms; }

int kx_client_fd(const kx_client *c) { return c->fd; }

/* ---- sending ---------------------------------------------------------- */

static int fail_closed(kx_client *c, kx_error *err, const char *what) {
  return kx_fail(err, KX_E_IO_ERROR, "%s %s: connection closed by the daemon", what, c->peer);
}

/* After EPIPE/ECONNRESET on a write: 1 when bytes from the daemon are waiting to be read.
 * The daemon closes mid-request after a frame error (too_large) and when it is busy or
 * shutting down, and in each case it sends its reply before closing; that reply, not
 * "connection closed", is what the caller must see. A closed peer has nothing more to
 * send once its bytes are here, so the wait is short: the client's timeout, at most 2 s. */
static int reply_waiting(kx_client *c) {
  if (c->rpos < c->rlen || (c->tls != NULL && kxc_tls_pending(c->tls)))
    return 1;
  int cap = c->timeout_ms > 0 && c->timeout_ms < 2000 ? c->timeout_ms : 2000;
  if (wait_fd(c->fd, POLLIN, cap) <= 0)
    return 0;
  char b;
  ssize_t n;
  do n = recv(c->fd, &b, 1, MSG_PEEK | MSG_DONTWAIT);
  while (n < 0 && errno == EINTR);
  return n > 0;
}

/* Writes every iovec, however the kernel splits it. sendmsg with MSG_NOSIGNAL is writev
 * that reports a closed peer as EPIPE instead of killing the process with SIGPIPE.
 * Returns 0 also when the daemon closed mid-write but answered first (reply_waiting): the
 * request is over and its reply is next in line for kx_client_recv_reply. */
static int send_all(kx_client *c, struct iovec *iov, int iovcnt, kx_error *err) {
  if (c->fd < 0)
    return kx_fail(err, KX_E_IO_ERROR, "send %s: the connection is closed", c->peer);
  if (c->peer_closed)
    return fail_closed(c, err, "send");
  while (iovcnt > 0 || (c->tls != NULL && kxc_tls_unsent(c->tls) > 0)) {
    if (iovcnt > 0 && iov->iov_len == 0) {
      iov++;
      iovcnt--;
      continue;
    }
    struct msghdr mh = {.msg_iov = iov,
                        .msg_iovlen = (size_t)(iovcnt < IOV_MAX ? iovcnt : IOV_MAX)};
    ssize_t n = c->tls != NULL ? kxc_tls_sendmsg(c->tls, c->fd, iov, (int)mh.msg_iovlen)
                               : sendmsg(c->fd, &mh, MSG_NOSIGNAL);
    if (n < 0) {
      if (errno == EINTR)
        continue;
      if (errno == EAGAIN || errno == EWOULDBLOCK) {
        int w = wait_fd(c->fd, POLLOUT, c->timeout_ms);
        if (w == 0)
          return kx_fail(err, KX_E_IO_ERROR,
                         "send %s: timed out after %d ms (the daemon is not reading)", c->peer,
                         c->timeout_ms);
        if (w < 0)
          return kx_fail(err, KX_E_IO_ERROR, "send %s: poll: %s", c->peer, strerror(errno));
        continue;
      }
      if (errno == EPIPE || errno == ECONNRESET) {
        c->peer_closed = 1;
        return reply_waiting(c) ? 0 : fail_closed(c, err, "send");
      }
      if (errno == EPROTO && c->tls != NULL)
        return kx_fail(err, KX_E_IO_ERROR, "send %s: TLS: %s", c->peer, kxc_tls_why(c->tls));
      return kx_fail(err, KX_E_IO_ERROR, "send %s: %s", c->peer, strerror(errno));
    }
    size_t left = (size_t)n;
    while (iovcnt > 0 && left >= iov->iov_len) {
      left -= iov->iov_len;
      iov++;
      iovcnt--;
    }
    if (iovcnt > 0) {
      iov->iov_base = (char *)iov->iov_base + left;
      iov->iov_len -= left;
    }
  }
  return 0;
}

/* Sends prefix + header text + the given payload pieces. */
static int send_frame(kx_client *c, const char *json, const struct iovec *pieces, int n_pieces,
                      uint64_t payload_len, kx_error *err) {
  size_t hlen = strlen(json);
  if (hlen > UINT32_MAX)
    return kx_fail(err, KX_E_TOO_LARGE, "header: %zu bytes do not fit a KXP1 frame", hlen);
  uint8_t prefix[KXP_PREFIX_LEN];
  kx_frame_prefix_encode(prefix, (uint32_t)hlen, payload_len);
  struct iovec *iov = malloc(sizeof *iov * (size_t)(n_pieces + 2));
  if (iov == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  iov[0] = (struct iovec){.iov_base = prefix, .iov_len = sizeof prefix};
  iov[1] = (struct iovec){.iov_base = (void *)json, .iov_len = hlen};
  if (n_pieces > 0)
    memcpy(iov + 2, pieces, sizeof *iov * (size_t)n_pieces);
  int rc = send_all(c, iov, n_pieces + 2, err);
  free(iov);
  return rc;
}

/* Prints hdr and sends it (then cJSON_Deletes it); NULL hdr: out of memory. */
static int send_object(kx_client *c, cJSON *hdr, const struct iovec *pieces, int n_pieces,
                       uint64_t payload_len, kx_error *err) {
  char *json = hdr != NULL ? cJSON_PrintUnformatted(hdr) : NULL;
  cJSON_Delete(hdr);
  if (json == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  int rc = send_frame(c, json, pieces, n_pieces, payload_len, err);
  cJSON_free(json);
  return rc;
}

int kx_client_send_export(kx_client *c, const kx_client_array *arrays, int n_arrays,
                          const kx_export_opts *opts, kx_error *err) {
  struct iovec *pieces = NULL;
  if (n_arrays > 0 && (pieces = malloc(sizeof *pieces * (size_t)n_arrays)) == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  uint64_t plen = 0;
  cJSON *hdr = kxc_build_export(arrays, n_arrays, opts, c->token, pieces, &plen, err);
  int rc = hdr == NULL ? -1 : send_object(c, hdr, pieces, n_arrays, plen, err);
  free(pieces);
  return rc;
}

int kx_client_send_raw(kx_client *c, const char *header_json, const void *payload,
                       uint64_t payload_len, kx_error *err) {
  if (payload_len > 0 && payload == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "payload: NULL with payload_len %llu",
                   (unsigned long long)payload_len);
  char *with_token;
  if (kxc_json_add_token(header_json, c->token, &with_token, err) < 0)
    return -1;
  struct iovec piece = {.iov_base = (void *)payload, .iov_len = (size_t)payload_len};
  int rc = send_frame(c, with_token != NULL ? with_token : header_json, &piece,
                      payload_len > 0 ? 1 : 0, payload_len, err);
  free(with_token);
  return rc;
}

int kx_client_send_op(kx_client *c, const char *op, const char *id, kx_error *err) {
  cJSON *hdr = cJSON_CreateObject();
  int bad = hdr == NULL || cJSON_AddStringToObject(hdr, "op", op ? op : "") == NULL ||
            (id != NULL && cJSON_AddStringToObject(hdr, "id", id) == NULL) ||
            (c->token != NULL && cJSON_AddStringToObject(hdr, "token", c->token) == NULL);
  if (bad) {
    cJSON_Delete(hdr);
    hdr = NULL;
  }
  return send_object(c, hdr, NULL, 0, 0, err);
}

int kx_client_send_stats_prometheus(kx_client *c, kx_error *err) {
  cJSON *hdr = cJSON_CreateObject();
  int bad = hdr == NULL || cJSON_AddStringToObject(hdr, "op", "stats") == NULL ||
            cJSON_AddTrueToObject(hdr, "prometheus") == NULL ||
            (c->token != NULL && cJSON_AddStringToObject(hdr, "token", c->token) == NULL);
  if (bad) {
    cJSON_Delete(hdr);
    hdr = NULL;
  }
  return send_object(c, hdr, NULL, 0, 0, err);
}

/* ---- receiving -------------------------------------------------------- */

int kx_client_recv_reply(kx_client *c, kx_reply *r, kx_error *err) {
  memset(r, 0, sizeof *r);
  if (c->fd < 0)
    return kx_fail(err, KX_E_IO_ERROR, "read %s: the connection is closed", c->peer);
  for (;;) {
    if (c->rpos < c->rlen) {
      size_t used = 0;
      kx_error ferr;
      int rc = kx_decoder_feed(&c->dec, c->rbuf + c->rpos, c->rlen - c->rpos, &used, &ferr);
      c->rpos += used;
      if (rc < 0)
        return kx_fail(err, KX_E_BAD_FRAME, "reply from %s: %s", c->peer, ferr.message);
      if (rc == 1) {
        kx_frame f;
        kx_decoder_take(&c->dec, &f);
        int prc = kxc_reply_parse(f.header, f.header_len, r, err);
        f.header = NULL; /* the reply owns it now */
        kx_frame_free(&f);
        return prc;
      }
      continue;
    }
    c->rpos = c->rlen = 0;
    ssize_t n = c->tls != NULL ? kxc_tls_recv(c->tls, c->fd, c->rbuf, sizeof c->rbuf)
                               : recv(c->fd, c->rbuf, sizeof c->rbuf, 0);
    if (n > 0) {
      c->rlen = (size_t)n;
      continue;
    }
    if (n == 0)
      return kx_fail(err, KX_E_IO_ERROR, "read %s: connection closed by the daemon%s", c->peer,
                     kx_decoder_partial(&c->dec) ? " in the middle of a reply" : "");
    if (errno == EINTR)
      continue;
    if (errno == EAGAIN || errno == EWOULDBLOCK) {
      int w = wait_fd(c->fd, POLLIN, c->timeout_ms);
      if (w == 0)
        return kx_fail(err, KX_E_IO_ERROR,
                       "read %s: no reply from the daemon within %d ms (the request timeout; "
                       "--timeout)",
                       c->peer, c->timeout_ms);
      if (w < 0)
        return kx_fail(err, KX_E_IO_ERROR, "read %s: poll: %s", c->peer, strerror(errno));
      continue;
    }
    if (errno == ECONNRESET)
      return fail_closed(c, err, "read");
    if (errno == EPROTO && c->tls != NULL) /* e.g. the daemon refused our certificate */
      return kx_fail(err, KX_E_IO_ERROR, "read %s: TLS: %s", c->peer, kxc_tls_why(c->tls));
    return kx_fail(err, KX_E_IO_ERROR, "read %s: %s", c->peer, strerror(errno));
  }
}

/* ---- one-call helpers ------------------------------------------------- */

int kx_client_export(kx_client *c, const kx_client_array *arrays, int n_arrays,
                     const kx_export_opts *opts, kx_reply *r, kx_error *err) {
  memset(r, 0, sizeof *r);
  if (kx_client_send_export(c, arrays, n_arrays, opts, err) < 0)
    return -1;
  return kx_client_recv_reply(c, r, err);
}

/* Sends {"op": op} and reads an ok reply (a failed one becomes -1 with its code). */
static int simple_op(kx_client *c, const char *op, kx_reply *r, kx_error *err) {
  if (kx_client_send_op(c, op, NULL, err) < 0 || kx_client_recv_reply(c, r, err) < 0)
    return -1;
  if (kx_reply_error(r, err) < 0) {
    kx_reply_free(r);
    return -1;
  }
  return 0;
}

int kx_client_ping(kx_client *c, char *version, size_t version_cap, kx_error *err) {
  kx_reply r;
  if (simple_op(c, "ping", &r, err) < 0)
    return -1;
  if (version != NULL && version_cap > 0) {
    const char *v = kx_reply_string(&r, "version");
    snprintf(version, version_cap, "%s", v ? v : "");
  }
  kx_reply_free(&r);
  return 0;
}

int kx_client_stats(kx_client *c, char **json_text, kx_error *err) {
  *json_text = NULL;
  kx_reply r;
  if (simple_op(c, "stats", &r, err) < 0)
    return -1;
  *json_text = kxc_json_print(kxc_reply_doc(&r), 1);
  kx_reply_free(&r);
  if (*json_text == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  return 0;
}
