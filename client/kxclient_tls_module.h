/* The client's TLS (kxclient_tls.h) as a loadable module, for kimodo-export: OpenSSL's
 * libssl and libcrypto are then loaded only for a tls: address, not by every convert or
 * --help (they were ~1.5-2.5 ms of each start, most of its relocations).
 *
 * The module (kimodo-export-tls.so, installed beside the S3 module under
 * LIBDIR/kimodo-export) holds kxclient_tls.c and exports one table of its entry points. The
 * CLI links kxclient_tls_load.c instead, whose kxc_tls_* load the module on first use; when
 * it cannot be loaded, kxc_tls_check_files (the first call of every TLS connect) fails with
 * io_error naming the module's path and the loader's reason. libkimodo-export and the
 * tests link kxclient_tls.c directly. */
#ifndef KX_CLIENT_TLS_MODULE_H
#define KX_CLIENT_TLS_MODULE_H

#include "common/module.h"
#include "kxclient_tls.h"

#define KX_TLS_MODULE_SYMBOL "kx_tls_module_api"
#define KX_TLS_MODULE_VERSION 1

typedef struct kx_tls_module {
  kx_module_head head;
  int (*connect)(int fd, const char *host, const kx_client_tls *opts, int timeout_ms,
                 const char *peer, kxc_tls **out, kx_error *err);
  void (*free)(kxc_tls *t);
  int (*check_files)(const kx_client_tls *opts, kx_error *err);
  ssize_t (*sendmsg)(kxc_tls *t, int fd, const struct iovec *iov, int iovcnt);
  size_t (*unsent)(const kxc_tls *t);
  ssize_t (*recv)(kxc_tls *t, int fd, void *buf, size_t cap);
  int (*pending)(const kxc_tls *t);
  const char *(*why)(const kxc_tls *t);
} kx_tls_module;

#endif
