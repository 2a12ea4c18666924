/* A store from a root string: a folder, or s3://BUCKET/PREFIX; see store.h. */
#include "store/s3_config.h"
#include "store/store.h"

static int s3_setup(const char *root, const kx_store_root_opts *o, kx_s3_config *c, kx_error *err) {
  if (kx_s3_config_init(c, root, o->s3_endpoint, o->s3_region, err) < 0)
    return -1;
  if (o->s3_virtual_hosted)
    c->path_style = 0;
  if (o->s3_timeout_ms != 0)
    c->timeout_ms = o->s3_timeout_ms > 0 ? o->s3_timeout_ms : 0;
  return kx_s3_credentials_load(o->s3_credentials_file, &c->cred, err);
}

int kx_store_open_root(const char *root, const kx_store_root_opts *o, kx_store **out,
                       kx_error *err) {
  kx_store_root_opts none = {0};
  if (o == NULL)
    o = &none;
  if (!kx_s3_is_uri(root))
    return kx_store_local_open(root, o->fsync, out, err);
  kx_s3_config c;
  if (s3_setup(root, o, &c, err) < 0)
    return -1;
  return kx_store_s3_open(&c, out, err);
}

int kx_store_check_root(const char *root, const kx_store_root_opts *o, kx_error *err) {
  kx_store_root_opts none = {0};
  if (!kx_s3_is_uri(root))
    return 0;
  kx_s3_config c;
  return s3_setup(root, o ? o : &none, &c, err);
}

int kx_store_root_s3_config(const char *root, const kx_store_root_opts *o, kx_s3_config *cfg,
                            kx_error *err) {
  kx_store_root_opts none = {0};
  return s3_setup(root, o ? o : &none, cfg, err);
}

int kx_store_root_is_s3(const char *root) { return kx_s3_is_uri(root); }
