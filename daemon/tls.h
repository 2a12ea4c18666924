/* TLS on the TCP listeners (--tls-cert, --tls-key, --tls-client-ca): the server's
 * certificate context, reloaded on SIGHUP (tls_ctx.c), the policy for public TCP listeners,
 * and a connection's TLS layer on its libuv stream (tls.c).
 *
 * The layer is OpenSSL over two memory BIOs, driven on the loop thread: ciphertext read from
 * the socket goes into one, plaintext comes out of SSL_read into the buffers conn.c's alloc
 * callback gives (a payload straight into its final buffer, as on plain TCP), and replies
 * go through SSL_write into the other, whose bytes are handed to uv_write. The socket is
 * read only while the handshake runs or conn.c reads, so backpressure, the timeouts and the
 * limits work on the plaintext exactly as on plain TCP. conn.c calls the kx_io_* functions
 * instead of libuv's; for a connection without TLS they are libuv's. */
#ifndef KX_TLS_H
#define KX_TLS_H

#include <stddef.h>
#include <stdint.h>
#include <uv.h>

#include "common/kx_error.h"
#include "config.h"

struct sockaddr;
typedef struct kx_conn kx_conn;
typedef struct kx_tls kx_tls;

/* ---- tls_ctx.c: certificates and policy ----------------------------------- */

/* The server's SSL_CTX (an opaque pointer, to keep OpenSSL's headers out of the daemon's)
 * built from cfg's tls-cert, tls-key and tls-client-ca: TLS 1.2 at least, the system's
 * cipher policy, client certificates required and verified when tls-client-ca is set.
 * Returns 0 and *out (kx_tls_ctx_free it), or -1 with err naming the setting and file. */
int kx_tls_ctx_new(const kx_config *cfg, void **out, kx_error *err);
void kx_tls_ctx_free(void *ctx);
/* "subject CN=..., expires ..." of the context's certificate, for log lines. */
void kx_tls_ctx_describe(void *ctx, char *out, size_t cap);

/* tls-cert and tls-key go together, tls-client-ca needs them: err names the setting. */
int kx_tls_check_settings(const kx_config *cfg, kx_error *err);

/* The rule for a TCP listener at sa (`what` names it in the message): on a non-loopback
 * address it needs TLS and either a token or client certificates, unless insecure-tcp.
 * Returns 0, or -1 with err (unauthorized) saying what to give. */
int kx_tls_check_listen(const kx_config *cfg, const struct sockaddr *sa, const char *what,
                        kx_error *err);

/* ---- tls.c: one connection ------------------------------------------------ */

/* Puts a TLS layer (server side, on ctx) on the accepted TCP connection c. Takes one of
 * c's references for its own handle, given back once kx_tls_close has closed it. Returns 0
 * or a libuv error (c is then without TLS and must be closed). */
int kx_tls_attach(kx_conn *c, void *ctx);
/* c is closing: the layer stops and its handle closes. */
void kx_tls_close(kx_conn *c);
/* Frees the layer (when c itself is freed). */
void kx_tls_free(kx_tls *t);
/* The handshake has not completed yet. */
int kx_tls_handshaking(const kx_conn *c);
/* Received bytes the layer holds that conn.c has not read yet (ciphertext, or plaintext
 * decrypted but not delivered). */
size_t kx_tls_buffered(const kx_conn *c);

/* libuv's stream calls, through the layer when c has one. */
int kx_io_read_start(kx_conn *c, uv_alloc_cb alloc_cb, uv_read_cb read_cb);
void kx_io_read_stop(kx_conn *c);
int kx_io_write(kx_conn *c, uv_write_t *req, const uv_buf_t *buf, uv_write_cb cb);
int kx_io_shutdown(kx_conn *c, uv_shutdown_t *req, uv_shutdown_cb cb);
/* Bytes the kernel holds for c that the loop has not read (ciphertext with TLS). */
int kx_io_kernel_queued(const kx_conn *c);
/* Bytes read from the socket so far (ciphertext with TLS; plaintext is c->bytes_read): the
 * unit of conn.c's owed_until, which kx_io_kernel_queued extends. */
uint64_t kx_io_bytes_in(const kx_conn *c);

#endif
