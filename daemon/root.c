/* The output root's store; see root.h. */
#include "root.h"

#include "log.h"

static int s3_config(const kx_config *cfg, kx_s3_config *s3, kx_error *err) {
  if (kx_s3_config_init(s3, cfg->root, cfg->s3_endpoint, cfg->s3_region, err) < 0) return -1;
  if (cfg->s3_virtual_hosted) s3->path_style = 0;
  return kx_s3_credentials_load(cfg->s3_credentials_file, &s3->cred, err);
}

int kx_root_check_s3(const kx_config *cfg, kx_error *err) {
  if (!kx_s3_is_uri(cfg->root)) return 0;
  kx_s3_config s3;
  return s3_config(cfg, &s3, err);
}

int kx_root_open(const kx_config *cfg, kx_store **out, kx_error *err) {
  int s3 = kx_s3_is_uri(cfg->root);
  if (s3) {
    kx_s3_config c;
    if (s3_config(cfg, &c, err) < 0 || kx_store_s3_open(&c, out, err) < 0) return -1;
  } else if (kx_store_local_open(cfg->root, cfg->fsync, out, err) < 0) {
    return -1;
  }
  kx_error rerr;
  int n = kx_store_recover(*out, &rerr);
  if (n < 0)
    kx_log_warn("--root %s: %s", cfg->root, rerr.message);
  else if (n > 0)
    kx_log("removed %d leftover %s below %s", n,
           s3 ? "incomplete upload(s)" : "temporary file(s)", cfg->root);
  return 0;
}

void kx_root_reload(const kx_config *cfg, kx_store *store) {
  if (!kx_s3_is_uri(cfg->root)) return;
  kx_s3_credentials cred;
  kx_error err;
  if (kx_s3_credentials_load(cfg->s3_credentials_file, &cred, &err) < 0) {
    kx_log_err("reload: %s; the S3 credentials are kept", err.message);
    return;
  }
  kx_store_s3_set_credentials(store, &cred);
  kx_log_info("reload: S3 credentials read again");
}
