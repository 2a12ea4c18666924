/* See module.h. */
#include "common/module.h"

#include <dlfcn.h>
#include <limits.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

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

static const void *try_open(const char *path, const char *symbol, int version, size_t size,
                            char *why, size_t cap) {
  char full[PATH_MAX];
  if (locate(path, full, sizeof full) < 0) {
    snprintf(why, cap, "%s: cannot make its path from the program's", path);
    return NULL;
  }
  void *h = dlopen(full, RTLD_NOW | RTLD_LOCAL);
  if (h == NULL) {
    snprintf(why, cap, "%s", dlerror());
    return NULL;
  }
  const kx_module_head *m = dlsym(h, symbol);
  if (m == NULL || m->version != version || m->size != size) {
    snprintf(why, cap, "%s: not a version %d module of this build", full, version);
    dlclose(h);
    return NULL;
  }
  return m;
}

static const void *load(const kx_module_slot *m, char *why, size_t cap) {
  const void *api = try_open(m->installed, m->symbol, m->version, m->size, why, cap);
  if (api != NULL || strcmp(m->installed, m->built) == 0)
    return api;
  char first[PATH_MAX + 512];
  snprintf(first, sizeof first, "%s", why);
  api = try_open(m->built, m->symbol, m->version, m->size, why, cap);
  if (api == NULL)
    snprintf(why, cap, "%s", first); /* the installed path's reason is the one to show */
  return api;
}

const void *kx_module_get(kx_module_slot *slot) {
  pthread_mutex_lock(&slot->lock);
  if (!slot->tried) {
    slot->api = load(slot, slot->why, sizeof slot->why);
    slot->tried = 1;
  }
  const void *api = slot->api;
  pthread_mutex_unlock(&slot->lock);
  return api;
}
