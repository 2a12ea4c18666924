/* The client's TLS (kx_client_connect_tls): OpenSSL over memory BIOs on the client's
 * non-blocking socket, so that every write goes out with MSG_NOSIGNAL (a closed daemon is
 * EPIPE, never SIGPIPE in the caller's process) and every wait stays kxclient.c's poll with
 * its timeout. The calls below behave as non-blocking send/recv: -1 with errno EAGAIN when
 * the socket must be waited for. Internal to the client library. */
#ifndef KX_CLIENT_TLS_H
#define KX_CLIENT_TLS_H

#include <stddef.h>
#include <sys/types.h>
#include <sys/uio.h>

#include "kxclient.h"

typedef struct kxc_tls kxc_tls;

/* Runs the handshake on the connected socket fd (non-blocking), verifying the daemon's
 * certificate for host (a name or an IP literal) unless opts say otherwise. peer names the
 * daemon in messages. Returns 0 and *out, or -1 with err (io_error: the handshake failed,
 * with OpenSSL's reason and what to check). */
int kxc_tls_connect(int fd, const char *host, const kx_client_tls *opts, int timeout_ms,
                    const char *peer, kxc_tls **out, kx_error *err);
void kxc_tls_free(kxc_tls *t);
/* The files opts names can be read (checked before connecting): 0, or -1 with err naming
 * tls-ca, tls-cert or tls-key and the file. */
int kxc_tls_check_files(const kx_client_tls *opts, kx_error *err);

/* Encrypts up to a chunk of iov and sends what it can: the plaintext bytes taken (0 with
 * iovcnt 0 once everything encrypted has been sent), or -1 with errno (EAGAIN: wait for
 * POLLOUT and call again; EPIPE, ECONNRESET). */
ssize_t kxc_tls_sendmsg(kxc_tls *t, int fd, const struct iovec *iov, int iovcnt);
/* Ciphertext encrypted but not yet taken by the kernel. */
size_t kxc_tls_unsent(const kxc_tls *t);
/* Decrypted bytes into buf: > 0, 0 at the end of the stream, or -1 with errno (EAGAIN: wait
 * for POLLIN; EPROTO: a TLS error, kxc_tls_why says which). */
ssize_t kxc_tls_recv(kxc_tls *t, int fd, void *buf, size_t cap);
/* Received bytes not yet decrypted or not yet returned. */
int kxc_tls_pending(const kxc_tls *t);
/* The last TLS error ("tlsv13 alert certificate required"). */
const char *kxc_tls_why(const kxc_tls *t);

#endif
