/* libkxclient: blocking KXP1 client over Unix or TCP sockets.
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

#include "net.h"

/* Replies are small JSON objects; the stats reply and a big batch's path list are the
 * largest. Payloads are never expected in replies but are tolerated (and dropped). */
#define KXC_MAX_REPLY_HEADER (64u << 20)
#define KXC_MAX_REPLY_PAYLOAD (16u << 20)
#define KXC_READ_BUF 65536
/* Shape entries and offsets travel as JSON numbers, which the daemon (like most JSON
 * readers) holds as doubles: exact only up to 2^53, the protocol's limit for both. */
#define KXC_JSON_INT_MAX (UINT64_C(1) << 53)

struct kx_client {
  int fd;
  int timeout_ms;
  int peer_closed; /* the daemon closed while a request was being written */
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

int kx_client_connect_tcp(const char *host, const char *port, int timeout_ms,
                          kx_client **out, kx_error *err) {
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

int kx_client_connect_tcp_addr(const char *hostport, int timeout_ms, kx_client **out,
                               kx_error *err) {
  *out = NULL;
  if (hostport == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "tcp: no address given");
  char host[256], port[64];
  const char *why;
  if (kx_net_split_host_port(hostport, 0, host, sizeof host, port, sizeof port, &why) < 0)
    return kx_fail(err, KX_E_BAD_REQUEST, "tcp: %s, got \"%s\"", why, hostport);
  return kx_client_connect_tcp(host, port, timeout_ms, out, err);
}

void kx_client_close(kx_client *c) {
  if (c == NULL)
    return;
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

/* ---- request headers -------------------------------------------------- */

/* Byte size of one array, checked against overflow. */
static int array_nbytes(const kx_client_array *a, uint64_t *nbytes, kx_error *err) {
  /* The daemon decides which dtypes it accepts; the client only needs the size to lay out
   * the payload. */
  size_t item = kx_descr_itemsize(a->dtype);
  if (item == 0)
    return kx_fail(err, KX_E_BAD_DTYPE, "arrays.%s.dtype: \"%s\" is not a numpy dtype string",
                   a->name, a->dtype ? a->dtype : "(null)");
  if (a->ndim < 1 || a->ndim > KX_MAX_DIMS)
    return kx_fail(err, KX_E_BAD_SHAPE, "arrays.%s.shape: %d dimensions, expected 1..%d",
                   a->name, a->ndim, KX_MAX_DIMS);
  uint64_t n = item;
  for (int d = 0; d < a->ndim; d++) {
    if (a->shape[d] > KXC_JSON_INT_MAX)
      return kx_fail(err, KX_E_BAD_SHAPE, "arrays.%s.shape[%d]: %llu exceeds 2^53", a->name, d,
                     (unsigned long long)a->shape[d]);
    if (a->shape[d] != 0 && n > UINT64_MAX / a->shape[d])
      return kx_fail(err, KX_E_BAD_SHAPE, "arrays.%s.shape: byte size overflows", a->name);
    n *= a->shape[d];
  }
  if (n > 0 && a->data == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "arrays.%s: data is NULL", a->name);
  *nbytes = n;
  return 0;
}

static int add_string(cJSON *obj, const char *key, const char *val) {
  return cJSON_AddStringToObject(obj, key, val) != NULL ? 0 : -1;
}

/* An integer as exact JSON text. cJSON prints numbers with %.15g and keeps that text when
 * it reads back within one ulp, so above 2^52 it can write a neighbour of the value; a raw
 * item is printed as given. */
static cJSON *json_uint(uint64_t v) {
  char buf[24];
  snprintf(buf, sizeof buf, "%llu", (unsigned long long)v);
  return cJSON_CreateRaw(buf);
}

/* Adds "arrays" to hdr. pieces (NULL when only the header is wanted) gets each array's
 * bytes, so the payload goes out with the sizes computed here. */
static int build_arrays(cJSON *hdr, const kx_client_array *arrays, int n_arrays,
                        struct iovec *pieces, uint64_t *payload_len, kx_error *err) {
  cJSON *objs = cJSON_AddObjectToObject(hdr, "arrays");
  if (objs == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  uint64_t off = 0;
  for (int i = 0; i < n_arrays; i++) {
    const kx_client_array *a = &arrays[i];
    if (a->name == NULL || a->name[0] == '\0' || strlen(a->name) >= KX_NAME_MAX)
      return kx_fail(err, KX_E_BAD_REQUEST, "arrays[%d].name: empty or longer than %d bytes",
                     i, KX_NAME_MAX - 1);
    if (cJSON_GetObjectItemCaseSensitive(objs, a->name) != NULL)
      return kx_fail(err, KX_E_BAD_REQUEST, "arrays.%s: given twice", a->name);
    uint64_t nb = 0;
    if (array_nbytes(a, &nb, err) < 0)
      return -1;
    cJSON *o = cJSON_AddObjectToObject(objs, a->name);
    cJSON *shape = o ? cJSON_AddArrayToObject(o, "shape") : NULL;
    if (shape == NULL || add_string(o, "dtype", a->dtype) < 0)
      return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
    for (int d = 0; d < a->ndim; d++) {
      cJSON *dim = json_uint(a->shape[d]);
      if (dim == NULL || !cJSON_AddItemToArray(shape, dim)) {
        cJSON_Delete(dim);
        return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
      }
    }
    if (off > KXC_JSON_INT_MAX)
      return kx_fail(err, KX_E_BAD_REQUEST, "arrays.%s.offset: %llu exceeds 2^53", a->name,
                     (unsigned long long)off);
    cJSON *jo = json_uint(off);
    if (jo == NULL || !cJSON_AddItemToObject(o, "offset", jo)) {
      cJSON_Delete(jo);
      return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
    }
    if (__builtin_add_overflow(off, nb, &off))
      return kx_fail(err, KX_E_BAD_SHAPE, "arrays.%s: payload size overflows 64 bits", a->name);
    if (pieces != NULL) /* nb bytes are in the caller's memory at data: they fit size_t */
      pieces[i] = (struct iovec){.iov_base = (void *)a->data, .iov_len = (size_t)nb};
  }
  *payload_len = off;
  return 0;
}

/* Replaces (or adds) hdr[key] with a copy of val. */
static int put_item(cJSON *hdr, const char *key, const cJSON *val) {
  cJSON *dup = cJSON_Duplicate(val, 1);
  if (dup == NULL)
    return -1;
  cJSON_DeleteItemFromObjectCaseSensitive(hdr, key);
  if (!cJSON_AddItemToObject(hdr, key, dup)) {
    cJSON_Delete(dup);
    return -1;
  }
  return 0;
}

static cJSON *build_export(const kx_client_array *arrays, int n_arrays,
                           const kx_export_opts *o, const char *fallback_token,
                           struct iovec *pieces, uint64_t *payload_len, kx_error *err) {
  if (o == NULL || o->output == NULL) {
    kx_fail(err, KX_E_BAD_REQUEST, "output: no output stem given");
    return NULL;
  }
  if (n_arrays < 0 || (n_arrays > 0 && arrays == NULL)) {
    kx_fail(err, KX_E_BAD_REQUEST, "arrays: bad array list");
    return NULL;
  }
  cJSON *hdr = cJSON_CreateObject();
  if (hdr == NULL) {
    kx_fail(err, KX_E_INTERNAL, "client: out of memory");
    return NULL;
  }
  int bad = add_string(hdr, "op", "export") < 0;
  if (o->id != NULL)
    bad |= add_string(hdr, "id", o->id) < 0;
  if (o->skeleton != NULL)
    bad |= add_string(hdr, "skeleton", o->skeleton) < 0;
  if (o->model != NULL)
    bad |= add_string(hdr, "model", o->model) < 0;
  if (o->fps > 0)
    bad |= cJSON_AddNumberToObject(hdr, "fps", o->fps) == NULL;
  bad |= add_string(hdr, "output", o->output) < 0;
  if (o->formats != NULL && o->n_formats >= 0) {
    cJSON *f = cJSON_AddArrayToObject(hdr, "formats");
    bad |= f == NULL;
    for (int i = 0; f != NULL && i < o->n_formats; i++) {
      cJSON *s = cJSON_CreateString(o->formats[i] ? o->formats[i] : "");
      bad |= s == NULL || !cJSON_AddItemToArray(f, s);
    }
  }
  bad |= cJSON_AddBoolToObject(hdr, "overwrite", o->overwrite != 0) == NULL;
  bad |= cJSON_AddBoolToObject(hdr, "compress", o->compress != 0) == NULL;
  const char *token = o->token != NULL ? o->token : fallback_token;
  if (token != NULL)
    bad |= add_string(hdr, "token", token) < 0;
  if (bad) {
    cJSON_Delete(hdr);
    kx_fail(err, KX_E_INTERNAL, "client: out of memory");
    return NULL;
  }
  if (build_arrays(hdr, arrays, n_arrays, pieces, payload_len, err) < 0) {
    cJSON_Delete(hdr);
    return NULL;
  }
  if (o->extra != NULL) {
    if (!cJSON_IsObject(o->extra)) {
      cJSON_Delete(hdr);
      kx_fail(err, KX_E_BAD_REQUEST, "extra: must be a JSON object");
      return NULL;
    }
    for (const cJSON *it = o->extra->child; it != NULL; it = it->next) {
      if (it->string == NULL)
        continue;
      if (strcmp(it->string, "arrays") == 0) {
        cJSON_Delete(hdr);
        kx_fail(err, KX_E_BAD_REQUEST,
                "extra.arrays: arrays are described by the array list, not by extra options");
        return NULL;
      }
      if (put_item(hdr, it->string, it) < 0) {
        cJSON_Delete(hdr);
        kx_fail(err, KX_E_INTERNAL, "client: out of memory");
        return NULL;
      }
    }
  }
  return hdr;
}

int kx_client_export_header(const kx_client_array *arrays, int n_arrays,
                            const kx_export_opts *opts, char **json, uint64_t *payload_len,
                            kx_error *err) {
  *json = NULL;
  uint64_t plen = 0;
  cJSON *hdr = build_export(arrays, n_arrays, opts, NULL, NULL, &plen, err);
  if (hdr == NULL)
    return -1;
  *json = cJSON_PrintUnformatted(hdr);
  cJSON_Delete(hdr);
  if (*json == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  if (payload_len != NULL)
    *payload_len = plen;
  return 0;
}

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
  if (c->rpos < c->rlen)
    return 1;
  int cap = c->timeout_ms > 0 && c->timeout_ms < 2000 ? c->timeout_ms : 2000;
  if (wait_fd(c->fd, POLLIN, cap) <= 0)
    return 0;
  char b;
  ssize_t n;
  do
    n = recv(c->fd, &b, 1, MSG_PEEK | MSG_DONTWAIT);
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
  while (iovcnt > 0) {
    if (iov->iov_len == 0) {
      iov++;
      iovcnt--;
      continue;
    }
    struct msghdr mh = {.msg_iov = iov, .msg_iovlen = (size_t)(iovcnt < IOV_MAX ? iovcnt : IOV_MAX)};
    ssize_t n = sendmsg(c->fd, &mh, MSG_NOSIGNAL);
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

/* Sends prefix + header + the given payload pieces. */
static int send_frame(kx_client *c, const cJSON *hdr, const struct iovec *pieces, int n_pieces,
                      uint64_t payload_len, kx_error *err) {
  char *json = cJSON_PrintUnformatted(hdr);
  if (json == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  size_t hlen = strlen(json);
  if (hlen > UINT32_MAX) {
    cJSON_free(json);
    return kx_fail(err, KX_E_TOO_LARGE, "header: %zu bytes do not fit a KXP1 frame", hlen);
  }
  uint8_t prefix[KXP_PREFIX_LEN];
  kx_frame_prefix_encode(prefix, (uint32_t)hlen, payload_len);
  struct iovec *iov = malloc(sizeof *iov * (size_t)(n_pieces + 2));
  if (iov == NULL) {
    cJSON_free(json);
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  }
  iov[0] = (struct iovec){.iov_base = prefix, .iov_len = sizeof prefix};
  iov[1] = (struct iovec){.iov_base = json, .iov_len = hlen};
  if (n_pieces > 0)
    memcpy(iov + 2, pieces, sizeof *iov * (size_t)n_pieces);
  int rc = send_all(c, iov, n_pieces + 2, err);
  free(iov);
  cJSON_free(json);
  return rc;
}

int kx_client_send_export(kx_client *c, const kx_client_array *arrays, int n_arrays,
                          const kx_export_opts *opts, kx_error *err) {
  struct iovec *pieces = NULL;
  if (n_arrays > 0 && (pieces = malloc(sizeof *pieces * (size_t)n_arrays)) == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  uint64_t plen = 0;
  cJSON *hdr = build_export(arrays, n_arrays, opts, c->token, pieces, &plen, err);
  int rc = hdr == NULL ? -1 : send_frame(c, hdr, pieces, n_arrays, plen, err);
  free(pieces);
  cJSON_Delete(hdr);
  return rc;
}

int kx_client_send_raw(kx_client *c, const cJSON *header, const void *payload,
                       uint64_t payload_len, kx_error *err) {
  if (!cJSON_IsObject(header))
    return kx_fail(err, KX_E_BAD_REQUEST, "header: must be a JSON object");
  if (payload_len > 0 && payload == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "payload: NULL with payload_len %llu",
                   (unsigned long long)payload_len);
  cJSON *hdr = cJSON_Duplicate(header, 1);
  if (hdr == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  if (c->token != NULL && cJSON_GetObjectItemCaseSensitive(hdr, "token") == NULL &&
      add_string(hdr, "token", c->token) < 0) {
    cJSON_Delete(hdr);
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  }
  struct iovec piece = {.iov_base = (void *)payload, .iov_len = (size_t)payload_len};
  int rc = send_frame(c, hdr, &piece, payload_len > 0 ? 1 : 0, payload_len, err);
  cJSON_Delete(hdr);
  return rc;
}

int kx_client_send_op(kx_client *c, const char *op, const char *id, kx_error *err) {
  cJSON *hdr = cJSON_CreateObject();
  int bad = hdr == NULL || add_string(hdr, "op", op ? op : "") < 0 ||
            (id != NULL && add_string(hdr, "id", id) < 0) ||
            (c->token != NULL && add_string(hdr, "token", c->token) < 0);
  int rc = bad ? kx_fail(err, KX_E_INTERNAL, "client: out of memory")
               : send_frame(c, hdr, NULL, 0, 0, err);
  cJSON_Delete(hdr);
  return rc;
}

int kx_client_send_stats_prometheus(kx_client *c, kx_error *err) {
  cJSON *hdr = cJSON_CreateObject();
  int bad = hdr == NULL || add_string(hdr, "op", "stats") < 0 ||
            cJSON_AddTrueToObject(hdr, "prometheus") == NULL ||
            (c->token != NULL && add_string(hdr, "token", c->token) < 0);
  int rc = bad ? kx_fail(err, KX_E_INTERNAL, "client: out of memory")
               : send_frame(c, hdr, NULL, 0, 0, err);
  cJSON_Delete(hdr);
  return rc;
}

/* ---- receiving -------------------------------------------------------- */

static char *dup_str(const char *s) {
  char *d = strdup(s ? s : "");
  return d;
}

/* Fills *r from a reply header. */
static int parse_reply(const char *json, size_t len, kx_reply *r, kx_error *err) {
  memset(r, 0, sizeof *r);
  r->samples = r->frames = -1;
  r->elapsed_ms = -1;
  cJSON *obj = cJSON_ParseWithLength(json, len);
  if (obj == NULL || !cJSON_IsObject(obj)) {
    cJSON_Delete(obj);
    return kx_fail(err, KX_E_BAD_FRAME, "reply: header is not a JSON object");
  }
  r->json = obj;
  r->ok = cJSON_IsTrue(cJSON_GetObjectItemCaseSensitive(obj, "ok"));
  const cJSON *id = cJSON_GetObjectItemCaseSensitive(obj, "id");
  if (cJSON_IsString(id) && (r->id = dup_str(id->valuestring)) == NULL)
    goto oom;
  r->code = KX_OK;
  const char *msg = "";
  if (!r->ok) {
    const cJSON *e = cJSON_GetObjectItemCaseSensitive(obj, "error");
    const cJSON *code = cJSON_GetObjectItemCaseSensitive(e, "code");
    const cJSON *m = cJSON_GetObjectItemCaseSensitive(e, "message");
    const char *name = cJSON_IsString(code) ? code->valuestring : "internal";
    snprintf(r->code_name, sizeof r->code_name, "%s", name);
    r->code = kx_code_from_name(name);
    if (r->code == KX_OK) /* "ok" as an error code makes no sense; keep it an error */
      r->code = KX_E_INTERNAL;
    if (cJSON_IsString(m))
      msg = m->valuestring;
    else if (!cJSON_IsObject(e))
      msg = "reply has ok=false but no error object";
  }
  if ((r->message = dup_str(msg)) == NULL)
    goto oom;
  const cJSON *paths = cJSON_GetObjectItemCaseSensitive(obj, "paths");
  if (cJSON_IsArray(paths)) {
    int n = cJSON_GetArraySize(paths);
    r->paths = calloc((size_t)n + 1, sizeof *r->paths);
    if (r->paths == NULL)
      goto oom;
    const cJSON *p;
    cJSON_ArrayForEach(p, paths) {
      if (!cJSON_IsString(p))
        continue;
      if ((r->paths[r->n_paths] = dup_str(p->valuestring)) == NULL)
        goto oom;
      r->n_paths++;
    }
  }
  const cJSON *v;
  if (cJSON_IsNumber(v = cJSON_GetObjectItemCaseSensitive(obj, "samples")))
    r->samples = (long)v->valuedouble;
  if (cJSON_IsNumber(v = cJSON_GetObjectItemCaseSensitive(obj, "frames")))
    r->frames = (long)v->valuedouble;
  if (cJSON_IsNumber(v = cJSON_GetObjectItemCaseSensitive(obj, "elapsed_ms")))
    r->elapsed_ms = v->valuedouble;
  return 0;
oom:
  kx_reply_free(r);
  return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
}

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
        int prc = parse_reply(f.header, f.header_len, r, err);
        kx_frame_free(&f);
        return prc;
      }
      continue;
    }
    c->rpos = c->rlen = 0;
    ssize_t n = recv(c->fd, c->rbuf, sizeof c->rbuf, 0);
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
        return kx_fail(err, KX_E_IO_ERROR, "read %s: no reply within %d ms", c->peer,
                       c->timeout_ms);
      if (w < 0)
        return kx_fail(err, KX_E_IO_ERROR, "read %s: poll: %s", c->peer, strerror(errno));
      continue;
    }
    if (errno == ECONNRESET)
      return fail_closed(c, err, "read");
    return kx_fail(err, KX_E_IO_ERROR, "read %s: %s", c->peer, strerror(errno));
  }
}

void kx_reply_free(kx_reply *r) {
  if (r == NULL)
    return;
  for (int i = 0; i < r->n_paths; i++)
    free(r->paths[i]);
  free(r->paths);
  free(r->message);
  free(r->id);
  cJSON_Delete(r->json);
  memset(r, 0, sizeof *r);
}

int kx_reply_error(const kx_reply *r, kx_error *err) {
  if (r->ok)
    return 0;
  if (r->code == KX_CODE_COUNT) /* a code newer than this build: keep its name visible */
    return kx_fail(err, KX_E_INTERNAL, "%s: %s", r->code_name, r->message ? r->message : "");
  return kx_fail(err, r->code, "%s", r->message ? r->message : "");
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
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(r.json, "version");
    snprintf(version, version_cap, "%s", cJSON_IsString(v) ? v->valuestring : "");
  }
  kx_reply_free(&r);
  return 0;
}

int kx_client_stats_json(kx_client *c, cJSON **obj, kx_error *err) {
  *obj = NULL;
  kx_reply r;
  if (simple_op(c, "stats", &r, err) < 0)
    return -1;
  *obj = r.json;
  r.json = NULL;
  kx_reply_free(&r);
  return 0;
}

int kx_client_stats(kx_client *c, char **json_text, kx_error *err) {
  *json_text = NULL;
  cJSON *obj;
  if (kx_client_stats_json(c, &obj, err) < 0)
    return -1;
  *json_text = cJSON_Print(obj);
  cJSON_Delete(obj);
  if (*json_text == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  return 0;
}
