/* The S3 entry points of store.h and s3_read.h, loading kimodo-export-s3.so on first use;
 * see s3_module.h. Linked instead of s3*.c (kxcore_nos3). */
#include "store/s3_module.h"

#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

#ifndef KX_S3_MODULE_PATH /* the installed module: absolute, or relative to the program's folder */
#define KX_S3_MODULE_PATH "../lib/kimodo-export/kimodo-export-s3.so"
#endif
/* where the build tree puts it, relative to bin/ */
#define KX_S3_MODULE_BUILT "../lib/kimodo-export/kimodo-export-s3.so"

static pthread_once_t once = PTHREAD_ONCE_INIT;
static const kx_s3_module *api;
static char why[PATH_MAX + 512]; /* when api is NULL: the path tried and the reason */

/* path, or the program's folder joined with it when relative: 0, or -1 when too long */
static int locate(const char *path, char *out, size_t cap) {
  if (path[0] == '/')
    return snprintf(out, cap, "%s", path) < (int)cap ? 0 : -1;
  char exe[PATH_MAX];
  ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 1);
  if (n <= 0)
    return -1;
  exe[n] = 0;
  char *slash = strrchr(exe, '/');
  if (slash)
    *slash = 0;
  return snprintf(out, cap, "%s/%s", exe, path) < (int)cap ? 0 : -1;
}

static const kx_s3_module *try_open(const char *path) {
  char full[PATH_MAX];
  if (locate(path, full, sizeof full) < 0) {
    snprintf(why, sizeof why, "%s: cannot make its path from the program's", path);
    return NULL;
  }
  void *h = dlopen(full, RTLD_NOW | RTLD_LOCAL); /* never closed: libcurl's global state */
  if (h == NULL) {
    snprintf(why, sizeof why, "%s", dlerror());
    return NULL;
  }
  const kx_s3_module *m = dlsym(h, KX_S3_MODULE_SYMBOL);
  if (m == NULL || m->version != KX_S3_MODULE_VERSION || m->size != sizeof *m) {
    snprintf(why, sizeof why, "%s: not a version %d S3 module of this build", full,
             KX_S3_MODULE_VERSION);
    dlclose(h);
    return NULL;
  }
  return m;
}

static void load(void) {
  api = try_open(KX_S3_MODULE_PATH);
  if (api == NULL && strcmp(KX_S3_MODULE_PATH, KX_S3_MODULE_BUILT) != 0) {
    char first[sizeof why];
    memcpy(first, why, sizeof why);
    api = try_open(KX_S3_MODULE_BUILT);
    if (api == NULL)
      memcpy(why, first, sizeof why); /* the installed path's reason is the one to show */
  }
}

static const kx_s3_module *module(kx_error *err) {
  pthread_once(&once, load);
  if (api == NULL)
    kx_fail(err, KX_E_IO_ERROR, "s3:// needs the S3 module, which did not load: %s", why);
  return api;
}

int kx_store_s3_open(const kx_s3_config *cfg, kx_store **out, kx_error *err) {
  *out = NULL;
  const kx_s3_module *m = module(err);
  return m ? m->store_open(cfg, out, err) : -1;
}

/* s points into the module, which is loaded then */
void kx_store_s3_set_credentials(kx_store *s, const kx_s3_credentials *cred) {
  api->store_set_credentials(s, cred);
}

int kx_s3_reader_open(const kx_s3_config *cfg, kx_s3_reader **out, kx_error *err) {
  *out = NULL;
  const kx_s3_module *m = module(err);
  return m ? m->reader_open(cfg, out, err) : -1;
}

void kx_s3_reader_close(kx_s3_reader *r) {
  if (r)
    api->reader_close(r);
}

int kx_s3_list(kx_s3_reader *r, const char *prefix, int page_keys, kx_s3_list_fn fn, void *ctx,
               kx_error *err) {
  return api->list(r, prefix, page_keys, fn, ctx, err);
}

int kx_s3_get(kx_s3_reader *r, const char *key, uint64_t max, uint8_t **buf, size_t *len,
              kx_error *err) {
  return api->get(r, key, max, buf, len, err);
}
