/* The arrays one push sends, from the files it read; see push_batch.h. */
#include "push_batch.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "import/import.h"

/* The protocol's dtypes: other arrays of a file (prompt text, ...) are skipped. */
static int pushable(const char *descr) { return kx_dtype_from_name(descr) != KX_DT_COUNT; }

static void shape_str(const kx_npz_array *a, char *buf, size_t cap) {
  size_t n = (size_t)snprintf(buf, cap, "[");
  for (int d = 0; d < a->ndim && n < cap; d++)
    n +=
        (size_t)snprintf(buf + n, cap - n, "%s%llu", d ? "," : "", (unsigned long long)a->shape[d]);
  if (n < cap)
    snprintf(buf + n, cap - n, "]");
}

static int same_layout(const kx_npz_array *a, const kx_npz_array *b) {
  if (strcmp(a->descr, b->descr) != 0 || a->ndim != b->ndim)
    return 0;
  for (int d = 0; d < a->ndim; d++)
    if (a->shape[d] != b->shape[d])
      return 0;
  return 1;
}

void kx_push_set_free(kx_push_set *s) {
  for (int i = 0; i < s->n; i++) free(s->owned[i]);
  s->n = 0;
}

int kx_push_set_check(const kx_npz *z0, const char *path0, const kx_npz *zf, const char *pathf,
                      kx_error *err) {
  int n0 = 0, nf = 0;
  for (int i = 0; i < z0->n; i++) n0 += pushable(z0->arrays[i].descr);
  for (int i = 0; i < zf->n; i++) nf += pushable(zf->arrays[i].descr);
  for (int i = 0; i < z0->n; i++) {
    const kx_npz_array *a = &z0->arrays[i];
    if (!pushable(a->descr))
      continue;
    const kx_npz_array *b = kx_npz_get(zf, a->name);
    if (b == NULL || !pushable(b->descr))
      return kx_fail(err, KX_E_BAD_REQUEST,
                     "%s: no array %s, which %s has; files of a batch "
                     "must hold the same arrays",
                     pathf, a->name, path0);
    if (!same_layout(a, b)) {
      char sa[128], sb[128];
      shape_str(a, sa, sizeof sa);
      shape_str(b, sb, sizeof sb);
      return kx_fail(err, KX_E_BAD_SHAPE,
                     "%s: %s is %s %s but %s %s in %s; files of a "
                     "batch must match",
                     pathf, a->name, b->descr, sb, a->descr, sa, path0);
    }
  }
  if (nf != n0)
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "%s: holds %d arrays to push, %s holds %d; files of "
                   "a batch must hold the same arrays",
                   pathf, nf, path0, n0);
  return 0;
}

int kx_push_set_build(kx_npz *z, char **paths, int n_files, kx_push_set *s, kx_error *err) {
  memset(s, 0, sizeof *s);
  for (int i = 0; i < z[0].n; i++) {
    const kx_npz_array *a = &z[0].arrays[i];
    if (!pushable(a->descr)) {
      fprintf(stderr, "warning: %s: skipping %s (dtype %s; the daemon takes <f4 <f8 |b1 |u1)\n",
              paths[0], a->name, a->descr);
      continue;
    }
    if (s->n == KX_MOTION_MAX_ARRAYS) {
      kx_push_set_free(s);
      return kx_fail(err, KX_E_BAD_REQUEST, "%s: more than %d arrays", paths[0],
                     KX_MOTION_MAX_ARRAYS);
    }
    if (n_files > 1 && a->ndim + 1 > KX_MAX_DIMS) {
      kx_push_set_free(s);
      return kx_fail(err, KX_E_BAD_SHAPE, "%s: %s has %d dimensions, too many to batch", paths[0],
                     a->name, a->ndim);
    }
    kx_client_array *ca = &s->arrays[s->n];
    ca->name = a->name;
    ca->dtype = a->descr;
    if (n_files == 1) {
      ca->ndim = a->ndim;
      memcpy(ca->shape, a->shape, sizeof a->shape[0] * (size_t)a->ndim);
      ca->data = a->data;
    } else {
      /* A batch is the files' bytes back to back: [B, ...shape]. */
      ca->ndim = a->ndim + 1;
      ca->shape[0] = (uint64_t)n_files;
      memcpy(ca->shape + 1, a->shape, sizeof a->shape[0] * (size_t)a->ndim);
      uint8_t *buf = malloc(a->nbytes * (size_t)n_files + 1);
      if (buf == NULL) {
        kx_push_set_free(s);
        return kx_fail(err, KX_E_INTERNAL, "out of memory stacking %s", a->name);
      }
      for (int f = 0; f < n_files; f++)
        memcpy(buf + a->nbytes * (size_t)f, kx_npz_get(&z[f], a->name)->data, a->nbytes);
      s->owned[s->n] = buf;
      ca->data = buf;
    }
    s->n++;
  }
  if (s->n == 0)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: no array with a dtype the daemon takes", paths[0]);
  return 0;
}

int kx_push_not_kimodo(const char *path, const kx_npz *z, kx_error *err) {
  const char *what = NULL;
  if (z != NULL) {
    if (!kx_npz_get(z, "local_rot_mats") && !kx_npz_get(z, "global_rot_mats") &&
        kx_npz_get(z, "pose_body"))
      what = "an AMASS NPZ";
  } else {
    uint8_t head[256];
    size_t n = 0;
    FILE *f = fopen(path, "rb");
    if (f != NULL) {
      n = fread(head, 1, sizeof head, f);
      fclose(f);
    }
    kx_import_format fmt = kx_import_detect(path, head, n);
    what = fmt == KX_IMPORT_BVH ? "a BVH file" : fmt == KX_IMPORT_CSV ? "a CSV file" : NULL;
  }
  if (what == NULL)
    return 0;
  kx_fail(err, KX_E_BAD_REQUEST,
          "%s: %s; push sends the arrays of Kimodo NPZ files as they are: `push --each` or "
          "`convert` read BVH, G1 CSV and AMASS files",
          path, what);
  return 1;
}
