/* The S3 entry points of store.h and s3_read.h, loading kimodo-export-s3.so on first use;
 * see s3_module.h. Linked instead of s3*.c (kxcore_nos3). */
#include "store/s3_module.h"

#ifndef KX_S3_MODULE_PATH /* the installed module: absolute, or relative to the program's folder */
#define KX_S3_MODULE_PATH "../lib/kimodo-export/kimodo-export-s3.so"
#endif

static kx_module_slot slot =
    KX_MODULE_SLOT(KX_S3_MODULE_PATH, "../lib/kimodo-export/kimodo-export-s3.so",
                   KX_S3_MODULE_SYMBOL, KX_S3_MODULE_VERSION, sizeof(kx_s3_module));
/* the table, for the calls that come after one that loaded it (on this thread, or on one
 * that handed over what the module made) */
#define API ((const kx_s3_module *)slot.api)

static const kx_s3_module *module(kx_error *err) {
  const kx_s3_module *api = kx_module_get(&slot);
  if (api == NULL)
    kx_fail(err, KX_E_IO_ERROR, "s3:// needs the S3 module, which did not load: %s", slot.why);
  return api;
}

int kx_store_s3_open(const kx_s3_config *cfg, kx_store **out, kx_error *err) {
  *out = NULL;
  const kx_s3_module *m = module(err);
  return m ? m->store_open(cfg, out, err) : -1;
}

/* s points into the module, which is loaded then */
void kx_store_s3_set_credentials(kx_store *s, const kx_s3_credentials *cred) {
  API->store_set_credentials(s, cred);
}

int kx_s3_reader_open(const kx_s3_config *cfg, kx_s3_reader **out, kx_error *err) {
  *out = NULL;
  const kx_s3_module *m = module(err);
  return m ? m->reader_open(cfg, out, err) : -1;
}

void kx_s3_reader_close(kx_s3_reader *r) {
  if (r)
    API->reader_close(r);
}

int kx_s3_list(kx_s3_reader *r, const char *prefix, int page_keys, kx_s3_list_fn fn, void *ctx,
               kx_error *err) {
  return API->list(r, prefix, page_keys, fn, ctx, err);
}

int kx_s3_get(kx_s3_reader *r, const char *key, uint64_t max, uint8_t **buf, size_t *len,
              kx_error *err) {
  return API->get(r, key, max, buf, len, err);
}
