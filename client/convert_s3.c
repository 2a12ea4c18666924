/* convert's S3 inputs; see convert_s3.h. */
#include "convert_s3.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "store/s3_read.h"

typedef struct lister {
  kx_inputs *in;
  int reader;
  const char *bucket, *name; /* name: "" or the folder name the keys go under */
  size_t skip;               /* bytes of the key before its relative path */
  const char *exact;         /* not NULL: only this key (a URI naming one object) */
  int listed;                /* objects under the prefix, of any name */
} lister;

/* A key's path under the prefix names a file a folder walk would take: no empty or hidden
 * segment, a motion extension. */
static int takes(const char *rel) {
  if (!rel[0] || rel[strlen(rel) - 1] == '/')
    return 0; /* the prefix itself, or a "folder" object */
  for (const char *seg = rel; seg; seg = strchr(seg, '/') ? strchr(seg, '/') + 1 : NULL)
    if (seg[0] == '.')
      return 0;
  return kx_inputs_is_motion_name(rel);
}

static int on_object(void *ctx, const char *key, uint64_t size, kx_error *err) {
  lister *l = ctx;
  if (l->exact && strcmp(key, l->exact) != 0)
    return 0;
  l->listed++;
  const char *rel = key + l->skip;
  if (!takes(rel))
    return 0;
  size_t np = strlen(l->bucket) + strlen(key) + 8, nr = strlen(l->name) + strlen(rel) + 2;
  char *path = malloc(np), *sub = malloc(nr);
  int rc = path && sub ? 0 : kx_fail(err, KX_E_INTERNAL, "out of memory");
  if (rc == 0) {
    snprintf(path, np, "s3://%s/%s", l->bucket, key);
    snprintf(sub, nr, "%s%s%s", l->name, l->name[0] ? "/" : "", rel);
    rc = kx_inputs_add(l->in, path, sub, err);
  }
  if (rc == 0) {
    kx_input *e = &l->in->v[l->in->n - 1];
    e->reader = l->reader;
    e->key = e->path + 6 + strlen(l->bucket);
    e->size = size;
  }
  free(path);
  free(sub);
  return rc;
}

/* The bucket's reader, in in->readers: its index, or -1. */
static int add_reader(kx_inputs *in, const char *uri, const kx_store_root_opts *o,
                      kx_s3_config *cfg, kx_error *err) {
  if (kx_store_root_s3_config(uri, o, cfg, err) < 0) {
    char msg[sizeof err->message];
    snprintf(msg, sizeof msg, "%s", err->message);
    return kx_fail(err, err->code, "%s: %s", uri, msg);
  }
  void *v = realloc(in->readers, sizeof *in->readers * (size_t)(in->n_readers + 1));
  if (v == NULL)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  in->readers = v;
  if (kx_s3_reader_open(cfg, &in->readers[in->n_readers], err) < 0)
    return -1;
  return in->n_readers++;
}

int kx_inputs_add_s3(kx_inputs *in, const char *uri, int several, const kx_store_root_opts *o,
                     int page_keys, kx_error *err) {
  kx_s3_config cfg;
  int reader = add_reader(in, uri, o, &cfg, err);
  if (reader < 0)
    return -1;
  /* a folder's name: the prefix's last segment, else the bucket */
  char name[KX_S3_KEY_MAX] = "", *p = cfg.prefix;
  size_t np = strlen(p);
  if (several) {
    const char *seg = p;
    for (size_t i = 0; i + 1 < np; i++)
      if (p[i] == '/')
        seg = p + i + 1;
    snprintf(name, sizeof name, "%.*s", np ? (int)(p + np - 1 - seg) : 64, np ? seg : cfg.bucket);
  }
  lister l = {in, reader, cfg.bucket, name, np, NULL, 0};
  if (kx_s3_list(in->readers[reader], p, page_keys, on_object, &l, err) < 0)
    return -1;
  size_t nu = strlen(uri);
  if (l.listed == 0 && np > 0 && uri[nu - 1] != '/') { /* s3://BUCKET/dir/walk.npz */
    p[np - 1] = 0;
    const char *base = strrchr(p, '/');
    l.exact = p;
    l.skip = base ? (size_t)(base + 1 - p) : 0;
    l.name = "";
    if (kx_s3_list(in->readers[reader], p, page_keys, on_object, &l, err) < 0)
      return -1;
  }
  if (l.listed == 0)
    return kx_fail(err, KX_E_IO_ERROR, "%s: no such object, and no object under that prefix", uri);
  return 0;
}

int kx_input_import_s3(const kx_inputs *in, const kx_input *f, kx_import_format from,
                       const kx_import_options *io, kx_imported *out, kx_error *err) {
  memset(out, 0, sizeof *out);
  const uint64_t limit = kx_import_size_limit(f->path, from, io);
  if (f->size > limit) /* refused before a byte is asked for */
    return kx_import_size_error(f->path, f->size, from, io, err);
  uint8_t *buf;
  size_t len;
  if (kx_s3_get(in->readers[f->reader], f->key, limit, &buf, &len, err) < 0)
    return err->code == KX_E_TOO_LARGE ? kx_import_size_error(f->path, limit + 1, from, io, err)
                                       : -1;
  int rc = kx_import_mem(f->path, buf, len, from, io, out, err);
  free(buf);
  return rc;
}
