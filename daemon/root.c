/* The output root's store; see root.h. */
#include "root.h"

#include "log.h"

static kx_store_root_opts root_opts(const kx_config *cfg) {
  return (kx_store_root_opts){.fsync = cfg->fsync,
                              .s3_endpoint = cfg->s3_endpoint,
                              .s3_region = cfg->s3_region,
                              .s3_credentials_file = cfg->s3_credentials_file,
                              .s3_virtual_hosted = cfg->s3_virtual_hosted,
                              .s3_timeout_ms = (long)(cfg->s3_timeout_s * 1000)};
}

int kx_root_check_s3(const kx_config *cfg, kx_error *err) {
  kx_store_root_opts o = root_opts(cfg);
  return kx_store_check_root(cfg->root, &o, err);
}

int kx_root_open(const kx_config *cfg, kx_store **out, kx_error *err) {
  int s3 = kx_store_root_is_s3(cfg->root);
  kx_store_root_opts o = root_opts(cfg);
  if (kx_store_open_root(cfg->root, &o, out, err) < 0)
    return -1;
  kx_store_defer_release(*out, 1); /* released after each reply (dispatch.c) */
  if (cfg->reuse_replaced)
    kx_store_reuse_replaced(*out, 1);
  kx_error rerr;
  int held = kx_store_hold(*out, &rerr); /* before recovery touches anything */
  if (held < 0) {
    *err = rerr;
    kx_store_close(*out);
    *out = NULL;
    return -1;
  }
  if (held > 0) {
    kx_log_warn("--root %s: cannot take the root's lease yet (%s); exports take it first",
                cfg->root, rerr.message);
    return 0;
  }
  int n = kx_store_recover(*out, &rerr);
  if (n < 0)
    kx_log_warn("--root %s: %s", cfg->root, rerr.message);
  else if (n > 0)
    kx_log("removed %d leftover %s below %s", n, s3 ? "incomplete upload(s)" : "temporary file(s)",
           cfg->root);
  return 0;
}

void kx_root_reload(const kx_config *cfg, kx_store *store) {
  if (!kx_s3_is_uri(cfg->root))
    return;
  kx_s3_credentials cred;
  kx_error err;
  if (kx_s3_credentials_load(cfg->s3_credentials_file, &cred, &err) < 0) {
    kx_log_err("reload: %s; the S3 credentials are kept", err.message);
    return;
  }
  kx_store_s3_set_credentials(store, &cred);
  kx_log_info("reload: S3 credentials read again");
}
