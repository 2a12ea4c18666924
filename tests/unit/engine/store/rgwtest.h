/* The store tests' Ceph RGW test gateway (tests/s3/rgw_server.sh): started, stopped or paused
 * in a folder, and the settings it writes to that folder's env file. */
#ifndef KX_TEST_RGWTEST_H
#define KX_TEST_RGWTEST_H

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "store/s3_config.h"

/* Runs rgw_server.sh CMD DIR; its exit status. */
static inline int rgw_gateway(const char *dir, const char *cmd) {
  const char *src = getenv("KX_SOURCE");
  char line[1400];
  snprintf(line, sizeof line, "%s/tests/s3/rgw_server.sh %s %s >/dev/null", src ? src : ".", cmd,
           dir);
  return system(line);
}

/* NAME's value in DIR/env into out; -1 when the file or the name is missing. */
static inline int rgw_env(const char *dir, const char *name, char *out, size_t cap) {
  char path[128], buf[512];
  snprintf(path, sizeof path, "%s/env", dir);
  FILE *f = fopen(path, "r");
  if (!f)
    return -1;
  int found = -1;
  size_t n = strlen(name);
  while (fgets(buf, sizeof buf, f))
    if (strncmp(buf, name, n) == 0 && buf[n] == '=') {
      size_t k = strcspn(buf + n + 1, "\n"); /* cut to cap, as the callers' fields are */
      if (k >= cap)
        k = cap - 1;
      memcpy(out, buf + n + 1, k);
      out[k] = 0;
      found = 0;
    }
  fclose(f);
  return found;
}

/* Makes a folder /tmp/kx-rgw-XXXXXX into dir, starts the gateway there and fills cfg for
 * uri with its endpoint, region and keys; -1 (with a message) when any of it fails. */
static inline int rgw_start_config(char dir[64], const char *uri, kx_s3_config *cfg) {
  strcpy(dir, "/tmp/kx-rgw-XXXXXX");
  if (!mkdtemp(dir) || rgw_gateway(dir, "start") != 0) {
    fprintf(stderr, "rgw_server.sh start failed (scripts/setup.sh installs radosgw)\n");
    return -1;
  }
  char endpoint[128], region[32];
  kx_error err;
  if (rgw_env(dir, "S3_ENDPOINT", endpoint, sizeof endpoint) < 0 ||
      rgw_env(dir, "S3_REGION", region, sizeof region) < 0 ||
      kx_s3_config_init(cfg, uri, endpoint, region, &err) < 0 ||
      rgw_env(dir, "S3_ACCESS_KEY", cfg->cred.access_key, sizeof cfg->cred.access_key) < 0 ||
      rgw_env(dir, "S3_SECRET_KEY", cfg->cred.secret_key, sizeof cfg->cred.secret_key) < 0)
    return -1;
  return 0;
}

#endif
