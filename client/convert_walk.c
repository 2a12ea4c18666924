/* The inputs of convert: files as given, folders walked recursively for files whose
 * extension names a Kimodo format; each with the stem it converts to. */
#include "convert_walk.h"

#include <dirent.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

#include "common/escape.h"
#include "job/naming.h"
#include "store/path.h"
#include "store/s3_read.h"

int kx_inputs_is_motion_name(const char *name) {
  const char *dot = strrchr(name, '.');
  return dot && (strcasecmp(dot, ".npz") == 0 || strcasecmp(dot, ".bvh") == 0 ||
                 strcasecmp(dot, ".csv") == 0);
}

static int add_error(kx_inputs *in, const char *path, const char *rel, const char *why,
                     kx_error *err);

int kx_inputs_add(kx_inputs *in, const char *path, const char *rel, kx_error *err) {
  return add_error(in, path, rel, NULL, err);
}

static int add_error(kx_inputs *in, const char *path, const char *rel, const char *why,
                     kx_error *err) {
  if (in->n == in->cap) {
    int cap = in->cap ? in->cap * 2 : 64;
    kx_input *v = realloc(in->v, sizeof *v * (size_t)cap);
    if (!v)
      return kx_fail(err, KX_E_INTERNAL, "out of memory");
    in->v = v, in->cap = cap;
  }
  kx_input *e = &in->v[in->n];
  *e = (kx_input){.reader = -1};
  e->path = strdup(path);
  e->rel = strdup(rel);
  e->stem = strdup(rel);
  e->error = why ? strdup(why) : NULL;
  in->n++; /* freed with the others from here on */
  if (!e->path || !e->rel || !e->stem || (why && !e->error))
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  char *dot = strrchr(e->stem, '.'), *slash = strrchr(e->stem, '/');
  if (dot && (!slash || dot > slash))
    *dot = 0; /* the stem rule drops the extension */
  return 0;
}

static int cmp_name(const void *a, const void *b) {
  return strcmp(*(char *const *)a, *(char *const *)b);
}

/* Marks a folder walked; 1 when it was already (a link loop, or the same folder twice). */
static int seen_before(kx_inputs *in, const struct stat *st, kx_error *err) {
  for (int i = 0; i < in->n_dirs; i++)
    if (in->dirs[i].dev == (unsigned long long)st->st_dev &&
        in->dirs[i].ino == (unsigned long long)st->st_ino)
      return 1;
  if (in->n_dirs == in->cap_dirs) {
    int cap = in->cap_dirs ? in->cap_dirs * 2 : 32;
    kx_dir_id *v = realloc(in->dirs, sizeof *v * (size_t)cap);
    if (!v)
      return kx_fail(err, KX_E_INTERNAL, "out of memory");
    in->dirs = v, in->cap_dirs = cap;
  }
  in->dirs[in->n_dirs++] = (kx_dir_id){st->st_dev, st->st_ino};
  return 0;
}

static void skip(kx_inputs *in, const char *prog, const char *path, const char *why) {
  in->skipped++;
  char shown[3 * KX_PATH_MAX];
  kx_escape_controls(path, shown, sizeof shown);
  fprintf(stderr, "%s: skipped %s: %s\n", prog, shown, why);
}

static int walk(kx_inputs *in, const char *dir, const char *rel, int depth, const char *prog,
                kx_error *err) {
  if (depth > 64)
    return kx_fail(err, KX_E_BAD_PATH, "%s: folders nested too deep", dir);
  DIR *d = opendir(dir);
  if (!d) { /* one failure among the others, not the end of the run */
    char why[160];
    snprintf(why, sizeof why, "%s: cannot read the folder: %s", dir, strerror(errno));
    return add_error(in, dir, rel[0] ? rel : ".", why, err);
  }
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
    if (stat(path, &st) != 0) {
      skip(in, prog, path, errno == ENOENT ? "a link to nothing" : strerror(errno));
      continue;
    }
    if (S_ISDIR(st.st_mode)) {
      int seen = seen_before(in, &st, err);
      if (seen == 1)
        skip(in, prog, path, "a folder already walked (a link loop?)");
      else
        rc = seen < 0 ? -1 : walk(in, path, sub, depth + 1, prog, err);
    } else if (!S_ISREG(st.st_mode)) {
      skip(in, prog, path,
           S_ISFIFO(st.st_mode)   ? "a FIFO, not a file"
           : S_ISSOCK(st.st_mode) ? "a socket, not a file"
                                  : "a device, not a file");
    } else if (kx_inputs_is_motion_name(names[i])) {
      rc = kx_inputs_add(in, path, sub, err);
    }
  }
  for (size_t i = 0; i < n; i++) free(names[i]);
  free(names);
  return rc;
}

/* A folder's own name, as `cp -r a b OUT/` keeps it ("." and "a/" name their folder). */
static int folder_name(const char *arg, char *out, size_t cap, kx_error *err) {
  char *real = realpath(arg, NULL);
  if (real == NULL)
    return kx_fail(err, KX_E_IO_ERROR, "%s: cannot resolve the folder", arg);
  const char *base = strrchr(real, '/');
  base = base ? base + 1 : real;
  int n = snprintf(out, cap, "%s", base);
  free(real);
  return n < 0 || (size_t)n >= cap ? kx_fail(err, KX_E_BAD_PATH, "%s: name too long", arg) : 0;
}

void kx_inputs_init(kx_inputs *in) { memset(in, 0, sizeof *in); }

int kx_inputs_add_arg(kx_inputs *in, const char *arg, int several, const char *prog,
                      kx_error *err) {
  struct stat st;
  if (strncmp(arg, "s3://", 5) == 0)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: s3:// inputs are convert's", arg);
  if (stat(arg, &st) != 0)
    return kx_fail(err, KX_E_IO_ERROR, "%s: no such file", arg);
  if (S_ISDIR(st.st_mode)) {
    /* one folder: its layout under OUTDIR; several: each under its own name */
    char name[KX_NAME_BYTES + 1] = "";
    if (several && folder_name(arg, name, sizeof name, err) != 0)
      return -1;
    int seen = seen_before(in, &st, err);
    return seen < 0 || (seen == 0 && walk(in, arg, name, 0, prog, err) != 0) ? -1 : 0;
  }
  const char *base = strrchr(arg, '/');
  return kx_inputs_add(in, arg, base ? base + 1 : arg, err);
}

int kx_inputs_collect(kx_inputs *in, char **args, int n, const char *prog, kx_error *err) {
  kx_inputs_init(in);
  for (int i = 0; i < n; i++)
    if (kx_inputs_add_arg(in, args[i], n > 1, prog, err) != 0)
      return -1;
  return 0;
}

typedef struct keyed {
  char *stem; /* the cleaned output stem */
  int i;
} keyed;

static int by_stem(const void *a, const void *b) {
  const keyed *x = a, *y = b;
  int c = strcmp(x->stem, y->stem);
  return c ? c : x->i - y->i;
}

int kx_inputs_clashes(const kx_inputs *in, const char *output, int **clash, kx_error *err) {
  *clash = malloc(sizeof **clash * (size_t)(in->n ? in->n : 1));
  keyed *k = calloc((size_t)(in->n ? in->n : 1), sizeof *k);
  int rc = *clash && k ? 0 : kx_fail(err, KX_E_INTERNAL, "out of memory");
  for (int i = 0; rc == 0 && i < in->n; i++) {
    (*clash)[i] = -1;
    char clean[KX_PATH_MAX], base[KX_PATH_MAX];
    kx_error ignored;
    const char *stem = output ? output : in->v[i].stem;
    /* a stem the rule refuses fails on its own when converted */
    if (kx_name_clean_stem(stem, clean, sizeof clean, base, sizeof base, &ignored) != 0)
      snprintf(clean, sizeof clean, "%s", stem);
    k[i] = (keyed){strdup(clean), i};
    if (k[i].stem == NULL)
      rc = kx_fail(err, KX_E_INTERNAL, "out of memory");
  }
  if (rc == 0)
    qsort(k, (size_t)in->n, sizeof *k, by_stem);
  for (int a = 0; rc == 0 && a < in->n;) {
    int b = a + 1;
    while (b < in->n && strcmp(k[a].stem, k[b].stem) == 0) b++;
    for (int j = a; b - a > 1 && j < b; j++) /* each names the first other one */
      (*clash)[k[j].i] = k[j == a ? a + 1 : a].i;
    a = b;
  }
  for (int i = 0; k && i < in->n; i++) free(k[i].stem);
  free(k);
  return rc;
}

int kx_inputs_clash_error(const kx_inputs *in, int i, int other, kx_error *err) {
  char clean[KX_PATH_MAX], base[KX_PATH_MAX];
  kx_error ignored;
  if (kx_name_clean_stem(in->v[i].stem, clean, sizeof clean, base, sizeof base, &ignored) != 0)
    snprintf(clean, sizeof clean, "%s", in->v[i].stem);
  return kx_fail(err, KX_E_EXISTS,
                 "%s: its output stem '%s' is also that of %s: neither is written (rename one, "
                 "or write them apart)",
                 in->v[i].path, clean, in->v[other].path);
}

void kx_inputs_free(kx_inputs *in) {
  for (int i = 0; i < in->n; i++)
    free(in->v[i].path), free(in->v[i].rel), free(in->v[i].stem), free(in->v[i].error);
  free(in->v);
  for (int i = 0; i < in->n_readers; i++) kx_s3_reader_close(in->readers[i]);
  free(in->readers);
  free(in->dirs);
  memset(in, 0, sizeof *in);
}
