/* libkxclient: a blocking KXP1 client (Unix socket, TCP or TLS over TCP, no event loop).
 *
 * Errors are kx_error values: a failure of the transport or of this side returns -1 with
 * err set: io_error for the transport (cannot connect, timeout, connection closed); for a
 * bad argument the code the daemon gives the same mistake (bad_dtype for a dtype that is
 * not a numpy dtype string, bad_shape for a dimension count, a dimension above 2^53 or a
 * byte size that overflows, bad_request for the rest); internal for out of memory. A reply
 * the daemon sends is a success at this level even when it says ok=false: the reply
 * carries the daemon's code and message.
 *
 * Pipelining: kx_client_send_* only write a request; kx_client_recv_reply reads the next
 * reply. A caller may send N requests and then read N replies, which come back in order.
 * When the daemon closes the connection while a request is still being written (it does so
 * after too_large, busy or shutting_down, having sent that error first), the send returns 0
 * as long as the daemon's bytes have arrived (waiting at most min(timeout, 2 s)): the next
 * kx_client_recv_reply calls return the replies it sent, ending with its error. Later sends
 * on that connection fail with io_error.
 * Not thread-safe: one client per thread.
 *
 * Self-contained: this header needs only kx_error.h and kx_dtype.h (installed beside it);
 * JSON goes in and out as text, and every string the library returns for the caller to
 * free is malloc'd (free it with free()). */
#ifndef KX_CLIENT_H
#define KX_CLIENT_H

#include <stddef.h>
#include <stdint.h>

#include "common/kx_dtype.h"
#include "common/kx_error.h"

#define KX_CLIENT_DEFAULT_TIMEOUT_MS 60000

typedef struct kx_client kx_client;

/* Connects to a Unix socket path. timeout_ms bounds the connect and every later wait for
 * the socket (0: wait forever). */
int kx_client_connect_unix(const char *path, int timeout_ms, kx_client **out, kx_error *err);
/* Connects to host:port (getaddrinfo; every address is tried in turn). */
int kx_client_connect_tcp(const char *host, const char *port, int timeout_ms, kx_client **out,
                          kx_error *err);
/* "HOST:PORT" or "[V6ADDR]:PORT" (an IPv6 literal in brackets, as the daemon's --tcp);
 * PORT a number or a service name. */
int kx_client_connect_tcp_addr(const char *hostport, int timeout_ms, kx_client **out,
                               kx_error *err);

/* TLS to a daemon started with --tls-cert (TLS 1.2 at least). The daemon's certificate is
 * verified against ca_file (or the system's CA store) and must name the host connected to
 * (a DNS name, or an IP address for an IP literal). */
typedef struct kx_client_tls {
  const char *ca_file;     /* PEM CA certificates to trust; NULL: the system's store */
  const char *cert_file;   /* PEM client certificate (mutual TLS, --tls-client-ca); NULL: none */
  const char *key_file;    /* its PEM private key; NULL: in cert_file */
  const char *server_name; /* the name the certificate must hold; NULL: the host */
} kx_client_tls;

/* As kx_client_connect_tcp, then the TLS handshake (bounded by timeout_ms as a whole);
 * tls NULL: every field NULL. A file of tls that cannot be read is io_error naming tls-ca,
 * tls-cert or tls-key, before connecting; a failed handshake is io_error with OpenSSL's
 * reason. Over TLS the client's calls and errors are the same as over TCP. */
int kx_client_connect_tls(const char *host, const char *port, const kx_client_tls *tls,
                          int timeout_ms, kx_client **out, kx_error *err);
/* "HOST:PORT" or "[V6ADDR]:PORT", as kx_client_connect_tcp_addr. */
int kx_client_connect_tls_addr(const char *hostport, const kx_client_tls *tls, int timeout_ms,
                               kx_client **out, kx_error *err);
/* Any address form: "unix:PATH" (or a path holding a '/'), "tcp:HOST:PORT",
 * "tls:HOST:PORT" (with tls, which may be NULL; tls is ignored for the others). */
int kx_client_connect_addr(const char *address, const kx_client_tls *tls, int timeout_ms,
                           kx_client **out, kx_error *err);
/* 1 when c talks TLS. */
int kx_client_is_tls(const kx_client *c);
void kx_client_close(kx_client *c);

/* Added to every request that does not carry its own token (NULL clears it). */
int kx_client_set_token(kx_client *c, const char *token, kx_error *err);
void kx_client_set_timeout(kx_client *c, int timeout_ms);
/* The socket. Over TLS a reply may already wait decrypted inside the client while the socket
 * is not readable, so poll() on it does not say whether a reply is there. */
int kx_client_fd(const kx_client *c);

/* ---- requests -------------------------------------------------------- */

/* One array of an export, in the caller's memory (C order, little-endian). The data is
 * written straight from this pointer; nothing is copied. */
typedef struct kx_client_array {
  const char *name;
  const char *dtype; /* "<f4", "<f8", "|b1" or "|u1" */
  int ndim;          /* 1..KX_MAX_DIMS */
  uint64_t shape[KX_MAX_DIMS];
  const void *data; /* itemsize * prod(shape) bytes */
} kx_client_array;

typedef struct kx_export_opts {
  const char *skeleton; /* NULL: not sent */
  const char *model;    /* NULL: not sent */
  double fps;           /* <= 0: not sent (the daemon's default, 30) */
  const char *output;   /* the stem; required */
  const char *const *formats;
  int n_formats; /* < 0 or formats NULL: not sent (defaults); 0: sent empty */
  int overwrite;
  int compress;
  const char *token; /* NULL: the client's token, if any */
  const char *id;    /* NULL: not sent */
  /* Extra keys merged into the header, as the text of a JSON object (NULL: none), e.g.
   * {"betas": [0.5, 1], "amass_z_up": false}. A key here replaces the one built from the
   * fields above ("arrays" excepted: it is refused, since it must describe the payload). */
  const char *extra_json;
} kx_export_opts;

/* Builds the export header (the JSON text) and the payload length: arrays are laid out in
 * the order given, back to back, starting at offset 0. Free *json with free(). */
int kx_client_export_header(const kx_client_array *arrays, int n_arrays, const kx_export_opts *opts,
                            char **json, uint64_t *payload_len, kx_error *err);

int kx_client_send_export(kx_client *c, const kx_client_array *arrays, int n_arrays,
                          const kx_export_opts *opts, kx_error *err);
/* {"op": op, "id": id?, "token": ...?}. */
int kx_client_send_op(kx_client *c, const char *op, const char *id, kx_error *err);
/* {"op": "stats", "prometheus": true, ...}: the reply also holds the metrics text
 * ("prometheus"). */
int kx_client_send_stats_prometheus(kx_client *c, kx_error *err);
/* Sends any header, the NUL-terminated text of a JSON object (bad_json when it is not
 * JSON, bad_request when not an object), and a raw payload; for tests and callers that
 * build their own requests. The text goes out as given, except that the client's token is
 * put first in the object when the header has no "token" key. */
int kx_client_send_raw(kx_client *c, const char *header_json, const void *payload,
                       uint64_t payload_len, kx_error *err);

/* ---- replies --------------------------------------------------------- */

typedef struct kx_reply {
  int ok;
  kx_code code;       /* KX_OK when ok; KX_CODE_COUNT for a code this build lacks */
  char code_name[32]; /* the code as sent ("" when ok) */
  char *message;      /* "" when ok */
  char *id;           /* NULL when the reply has none */
  int n_paths;
  char **paths;      /* relative to the daemon's output root, in the order written */
  long samples;      /* -1 when absent */
  long frames;       /* -1 when absent */
  double elapsed_ms; /* -1 when absent */
  char *json;        /* the whole reply object as received (NUL-terminated JSON text) */
  size_t json_len;
  struct kx_reply_doc *doc; /* private: the parsed reply, for kx_reply_string/number */
} kx_reply;

/* Reads the next reply. Returns 0 with *r filled (free with kx_reply_free), or -1:
 * io_error (timeout, closed connection, read error) or bad_frame (not a KXP1 reply). */
int kx_client_recv_reply(kx_client *c, kx_reply *r, kx_error *err);
void kx_reply_free(kx_reply *r);
/* Copies a failed reply's code and message into *err and returns -1; returns 0 when ok. */
int kx_reply_error(const kx_reply *r, kx_error *err);
/* A top-level member of the reply ("version" of a ping, a counter of stats): the string
 * (valid until kx_reply_free), or NULL when the key is absent or not a string. */
const char *kx_reply_string(const kx_reply *r, const char *key);
/* The number at key in *out and 0, or -1 when the key is absent or not a number. */
int kx_reply_number(const kx_reply *r, const char *key, double *out);

/* ---- one-call helpers (send, then receive) ----------------------------- */

int kx_client_export(kx_client *c, const kx_client_array *arrays, int n_arrays,
                     const kx_export_opts *opts, kx_reply *r, kx_error *err);
/* These fail (-1) also when the daemon answers ok=false, with its code and message. */
int kx_client_ping(kx_client *c, char *version, size_t version_cap, kx_error *err);
/* The stats reply as JSON text (formatted; free it with free()). */
int kx_client_stats(kx_client *c, char **json_text, kx_error *err);

#endif
