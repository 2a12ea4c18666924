/* kxclient_tls.h's calls, loading kimodo-export-tls.so on first use; see
 * kxclient_tls_module.h. Linked instead of kxclient_tls.c (kimodo-export). */
#include "kxclient_tls_module.h"

#ifndef KX_TLS_MODULE_PATH /* the installed module: absolute, or relative to the program's folder */
#define KX_TLS_MODULE_PATH "../lib/kimodo-export/kimodo-export-tls.so"
#endif

static kx_module_slot slot =
    KX_MODULE_SLOT(KX_TLS_MODULE_PATH, "../lib/kimodo-export/kimodo-export-tls.so",
                   KX_TLS_MODULE_SYMBOL, KX_TLS_MODULE_VERSION, sizeof(kx_tls_module));
/* the table, for the calls that come after one that loaded it (on this thread, or on one
 * that handed over what the module made) */
#define API ((const kx_tls_module *)slot.api)

/* kxclient.c checks the files before every connect, so this is where the module loads */
int kxc_tls_check_files(const kx_client_tls *opts, kx_error *err) {
  const kx_tls_module *api = kx_module_get(&slot);
  if (api == NULL)
    return kx_fail(err, KX_E_IO_ERROR, "tls: needs the TLS module, which did not load: %s",
                   slot.why);
  return api->check_files(opts, err);
}

/* the calls below come after kxc_tls_check_files succeeded, so the table is there */
int kxc_tls_connect(int fd, const char *host, const kx_client_tls *opts, int timeout_ms,
                    const char *peer, kxc_tls **out, kx_error *err) {
  return API->connect(fd, host, opts, timeout_ms, peer, out, err);
}

void kxc_tls_free(kxc_tls *t) {
  if (t != NULL)
    API->free(t);
}

ssize_t kxc_tls_sendmsg(kxc_tls *t, int fd, const struct iovec *iov, int iovcnt) {
  return API->sendmsg(t, fd, iov, iovcnt);
}

size_t kxc_tls_unsent(const kxc_tls *t) { return API->unsent(t); }

ssize_t kxc_tls_recv(kxc_tls *t, int fd, void *buf, size_t cap) {
  return API->recv(t, fd, buf, cap);
}

int kxc_tls_pending(const kxc_tls *t) { return API->pending(t); }

const char *kxc_tls_why(const kxc_tls *t) { return API->why(t); }
