/* The S3 store as a loadable module, for programs that should not load libcurl, libxml2
 * and what they pull in (OpenSSL's TLS users, ICU, GnuTLS, Kerberos, LDAP) unless an
 * s3:// path is used: kimodo-export starts in ~2 ms without them against ~21 ms with them.
 *
 * The module (kimodo-export-s3.so, installed under LIBDIR/kimodo-export) holds s3*.c and
 * exports one symbol, a table of the entry points below. A program linked with
 * s3_module.c instead of s3*.c gets the same functions (store.h, s3_read.h): the first
 * call loads the module; when it cannot be loaded, the calls that return an error fail
 * with io_error naming the module's path and the loader's reason. The daemon links s3*.c
 * directly. */
#ifndef KX_STORE_S3_MODULE_H
#define KX_STORE_S3_MODULE_H

#include <stddef.h>
#include <stdint.h>

#include "common/kx_error.h"
#include "common/module.h"
#include "store/s3_read.h"
#include "store/store.h"

#define KX_S3_MODULE_SYMBOL "kx_s3_module_api"
#define KX_S3_MODULE_VERSION 1

typedef struct kx_s3_module {
  kx_module_head head;
  int (*store_open)(const kx_s3_config *cfg, kx_store **out, kx_error *err);
  void (*store_set_credentials)(kx_store *s, const kx_s3_credentials *cred);
  int (*reader_open)(const kx_s3_config *cfg, kx_s3_reader **out, kx_error *err);
  void (*reader_close)(kx_s3_reader *r);
  int (*list)(kx_s3_reader *r, const char *prefix, int page_keys, kx_s3_list_fn fn, void *ctx,
              kx_error *err);
  int (*get)(kx_s3_reader *r, const char *key, uint64_t max, uint8_t **buf, size_t *len,
             kx_error *err);
} kx_s3_module;

#endif
