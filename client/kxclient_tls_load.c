/* kxclient_tls.h's calls, loading kimodo-export-tls.so on first use; see
 * kxclient_tls_module.h. Linked instead of kxclient_tls.c (kimodo-export). */
#include <limits.h>
#include <pthread.h>

#include "kxclient_tls_module.h"

#ifndef KX_TLS_MODULE_PATH /* the installed module: absolute, or relative to the program's folder */
#define KX_TLS_MODULE_PATH "../lib/kimodo-export/kimodo-export-tls.so"
#endif
/* where the build tree puts it, relative to bin/ */
#define KX_TLS_MODULE_BUILT "../lib/kimodo-export/kimodo-export-tls.so"

static pthread_once_t once = PTHREAD_ONCE_INIT;
static const kx_tls_module *api;
static char why[PATH_MAX + 512]; /* when api is NULL: the path tried and the reason */

static void load(void) {
  api = kx_module_load(KX_TLS_MODULE_PATH, KX_TLS_MODULE_BUILT, KX_TLS_MODULE_SYMBOL,
                       KX_TLS_MODULE_VERSION, sizeof(kx_tls_module), why, sizeof why);
}

/* kxclient.c checks the files before every connect, so this is where the module loads */
int kxc_tls_check_files(const kx_client_tls *opts, kx_error *err) {
  pthread_once(&once, load);
  if (api == NULL)
    return kx_fail(err, KX_E_IO_ERROR, "tls: needs the TLS module, which did not load: %s", why);
  return api->check_files(opts, err);
}

/* the calls below come after kxc_tls_check_files succeeded, so api is set */
int kxc_tls_connect(int fd, const char *host, const kx_client_tls *opts, int timeout_ms,
                    const char *peer, kxc_tls **out, kx_error *err) {
  return api->connect(fd, host, opts, timeout_ms, peer, out, err);
}

void kxc_tls_free(kxc_tls *t) {
  if (t != NULL)
    api->free(t);
}

ssize_t kxc_tls_sendmsg(kxc_tls *t, int fd, const struct iovec *iov, int iovcnt) {
  return api->sendmsg(t, fd, iov, iovcnt);
}

size_t kxc_tls_unsent(const kxc_tls *t) { return api->unsent(t); }

ssize_t kxc_tls_recv(kxc_tls *t, int fd, void *buf, size_t cap) {
  return api->recv(t, fd, buf, cap);
}

int kxc_tls_pending(const kxc_tls *t) { return api->pending(t); }

const char *kxc_tls_why(const kxc_tls *t) { return api->why(t); }
