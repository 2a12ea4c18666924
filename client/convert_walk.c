/* The inputs of convert: files as given, folders walked recursively for files whose
 * extension names a Kimodo format; each with the stem it converts to. */
#include "convert_walk.h"

#include <dirent.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

#include "store/path.h"

static int has_motion_ext(const char *name) {
  const char *dot = strrchr(name, '.');
  return dot && (strcasecmp(dot, ".npz") == 0 || strcasecmp(dot, ".bvh") == 0 ||
                 strcasecmp(dot, ".csv") == 0);
}

static int add(kx_inputs *in, const char *path, const char *rel, kx_error *err) {
  if (in->n == in->cap) {
    int cap = in->cap ? in->cap * 2 : 64;
    kx_input *v = realloc(in->v, sizeof *v * (size_t)cap);
    if (!v)
      return kx_fail(err, KX_E_INTERNAL, "out of memory");
    in->v = v, in->cap = cap;
  }
  kx_input *e = &in->v[in->n];
  e->path = strdup(path);
  e->stem = strdup(rel);
  if (!e->path || !e->stem)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  char *dot = strrchr(e->stem, '.'), *slash = strrchr(e->stem, '/');
  if (dot && (!slash || dot > slash))
    *dot = 0; /* the stem rule drops the extension */
  in->n++;
  return 0;
}

static int cmp_name(const void *a, const void *b) {
  return strcmp(*(char *const *)a, *(char *const *)b);
}

static int walk(kx_inputs *in, const char *dir, const char *rel, int depth, kx_error *err) {
  if (depth > 64)
    return kx_fail(err, KX_E_BAD_PATH, "%s: folders nested too deep", dir);
  DIR *d = opendir(dir);
  if (!d)
    return kx_fail(err, KX_E_IO_ERROR, "%s: cannot read the folder", dir);
  char **names = NULL;
  size_t n = 0, cap = 0;
  struct dirent *e;
  int rc = 0;
  while ((e = readdir(d)) != NULL) {
    if (e->d_name[0] == '.')
      continue; /* hidden files and the stores' temporaries */
    if (n == cap) {
      cap = cap ? cap * 2 : 32;
      char **v = realloc(names, sizeof *v * cap);
      if (!v) {
        rc = kx_fail(err, KX_E_INTERNAL, "out of memory");
        break;
      }
      names = v;
    }
    if (!(names[n] = strdup(e->d_name))) {
      rc = kx_fail(err, KX_E_INTERNAL, "out of memory");
      break;
    }
    n++;
  }
  closedir(d);
  if (rc == 0)
    qsort(names, n, sizeof *names, cmp_name); /* the same order every run */
  for (size_t i = 0; rc == 0 && i < n; i++) {
    char path[KX_PATH_MAX], sub[KX_PATH_MAX];
    struct stat st;
    if (snprintf(path, sizeof path, "%s/%s", dir, names[i]) >= (int)sizeof path ||
        snprintf(sub, sizeof sub, "%s%s%s", rel, rel[0] ? "/" : "", names[i]) >= (int)sizeof sub) {
      rc = kx_fail(err, KX_E_BAD_PATH, "%s/%s: path too long", dir, names[i]);
      break;
    }
    if (stat(path, &st) != 0)
      continue;
    if (S_ISDIR(st.st_mode))
      rc = walk(in, path, sub, depth + 1, err);
    else if (S_ISREG(st.st_mode) && has_motion_ext(names[i]))
      rc = add(in, path, sub, err);
  }
  for (size_t i = 0; i < n; i++) free(names[i]);
  free(names);
  return rc;
}

int kx_inputs_collect(kx_inputs *in, char **args, int n, kx_error *err) {
  memset(in, 0, sizeof *in);
  for (int i = 0; i < n; i++) {
    struct stat st;
    if (stat(args[i], &st) != 0)
      return kx_fail(err, KX_E_IO_ERROR, "%s: no such file", args[i]);
    if (S_ISDIR(st.st_mode)) {
      if (walk(in, args[i], "", 0, err) != 0)
        return -1;
    } else {
      const char *base = strrchr(args[i], '/');
      if (add(in, args[i], base ? base + 1 : args[i], err) != 0)
        return -1;
    }
  }
  return 0;
}

void kx_inputs_free(kx_inputs *in) {
  for (int i = 0; i < in->n; i++) free(in->v[i].path), free(in->v[i].stem);
  free(in->v);
  memset(in, 0, sizeof *in);
}
