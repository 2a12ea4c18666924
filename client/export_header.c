/* The export request header: the opts fields, "arrays" with each array's dtype, shape and
 * offset in the payload, and the caller's extra keys. */
#include "export_header.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "json_text.h"

/* Shape entries and offsets travel as JSON numbers, which the daemon (like most JSON
 * readers) holds as doubles: exact only up to 2^53, the protocol's limit for both. */
#define KXC_JSON_INT_MAX (UINT64_C(1) << 53)

/* Byte size of one array, checked against overflow. */
static int array_nbytes(const kx_client_array *a, uint64_t *nbytes, kx_error *err) {
  /* The daemon decides which dtypes it accepts; the client only needs the size to lay out
   * the payload. */
  size_t item = kx_descr_itemsize(a->dtype);
  if (item == 0)
    return kx_fail(err, KX_E_BAD_DTYPE, "arrays.%s.dtype: \"%s\" is not a numpy dtype string",
                   a->name, a->dtype ? a->dtype : "(null)");
  if (a->ndim < 1 || a->ndim > KX_MAX_DIMS)
    return kx_fail(err, KX_E_BAD_SHAPE, "arrays.%s.shape: %d dimensions, expected 1..%d", a->name,
                   a->ndim, KX_MAX_DIMS);
  for (int d = 0; d < a->ndim; d++)
    if (a->shape[d] > KXC_JSON_INT_MAX)
      return kx_fail(err, KX_E_BAD_SHAPE, "arrays.%s.shape[%d]: %llu exceeds 2^53", a->name, d,
                     (unsigned long long)a->shape[d]);
  uint64_t n;
  if (kx_shape_bytes(a->ndim, a->shape, item, &n) != 0) /* the daemon's own rule */
    return kx_fail(err, KX_E_BAD_SHAPE, "arrays.%s.shape: byte size overflows", a->name);
  if (n > 0 && a->data == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "arrays.%s: data is NULL", a->name);
  *nbytes = n;
  return 0;
}

static int add_string(cJSON *obj, const char *key, const char *val) {
  return cJSON_AddStringToObject(obj, key, val) != NULL ? 0 : -1;
}

/* An integer as exact JSON text. cJSON prints numbers with %.15g and keeps that text when
 * it reads back within one ulp, so above 2^52 it can write a neighbour of the value; a raw
 * item is printed as given. */
static cJSON *json_uint(uint64_t v) {
  char buf[24];
  snprintf(buf, sizeof buf, "%llu", (unsigned long long)v);
  return cJSON_CreateRaw(buf);
}

/* Adds "arrays" to hdr. pieces (NULL when only the header is wanted) gets each array's
 * bytes, so the payload goes out with the sizes computed here. */
static int build_arrays(cJSON *hdr, const kx_client_array *arrays, int n_arrays,
                        struct iovec *pieces, uint64_t *payload_len, kx_error *err) {
  cJSON *objs = cJSON_AddObjectToObject(hdr, "arrays");
  if (objs == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  uint64_t off = 0;
  for (int i = 0; i < n_arrays; i++) {
    const kx_client_array *a = &arrays[i];
    if (a->name == NULL || a->name[0] == '\0' || strlen(a->name) >= KX_NAME_MAX)
      return kx_fail(err, KX_E_BAD_REQUEST, "arrays[%d].name: empty or longer than %d bytes", i,
                     KX_NAME_MAX - 1);
    if (cJSON_GetObjectItemCaseSensitive(objs, a->name) != NULL)
      return kx_fail(err, KX_E_BAD_REQUEST, "arrays.%s: given twice", a->name);
    uint64_t nb = 0;
    if (array_nbytes(a, &nb, err) < 0)
      return -1;
    cJSON *o = cJSON_AddObjectToObject(objs, a->name);
    cJSON *shape = o ? cJSON_AddArrayToObject(o, "shape") : NULL;
    if (shape == NULL || add_string(o, "dtype", a->dtype) < 0)
      return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
    for (int d = 0; d < a->ndim; d++) {
      cJSON *dim = json_uint(a->shape[d]);
      if (dim == NULL || !cJSON_AddItemToArray(shape, dim)) {
        cJSON_Delete(dim);
        return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
      }
    }
    if (off > KXC_JSON_INT_MAX)
      return kx_fail(err, KX_E_BAD_REQUEST, "arrays.%s.offset: %llu exceeds 2^53", a->name,
                     (unsigned long long)off);
    cJSON *jo = json_uint(off);
    if (jo == NULL || !cJSON_AddItemToObject(o, "offset", jo)) {
      cJSON_Delete(jo);
      return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
    }
    if (__builtin_add_overflow(off, nb, &off))
      return kx_fail(err, KX_E_BAD_SHAPE, "arrays.%s: payload size overflows 64 bits", a->name);
    if (pieces != NULL) /* nb bytes are in the caller's memory at data: they fit size_t */
      pieces[i] = (struct iovec){.iov_base = (void *)a->data, .iov_len = (size_t)nb};
  }
  *payload_len = off;
  return 0;
}

/* Replaces (or adds) hdr[key] with a copy of val. */
static int put_item(cJSON *hdr, const char *key, const cJSON *val) {
  cJSON *dup = cJSON_Duplicate(val, 1);
  if (dup == NULL)
    return -1;
  cJSON_DeleteItemFromObjectCaseSensitive(hdr, key);
  if (!cJSON_AddItemToObject(hdr, key, dup)) {
    cJSON_Delete(dup);
    return -1;
  }
  return 0;
}

/* Merges the caller's extra keys (JSON object text) into hdr. */
static int merge_extra(cJSON *hdr, const char *extra_json, kx_error *err) {
  cJSON *extra = cJSON_ParseWithOpts(extra_json, NULL, 1);
  if (extra == NULL)
    return kx_fail(err, KX_E_BAD_JSON, "extra_json: not valid JSON text");
  int rc = 0;
  if (!cJSON_IsObject(extra))
    rc = kx_fail(err, KX_E_BAD_REQUEST, "extra_json: must be a JSON object");
  for (const cJSON *it = extra->child; rc == 0 && it != NULL; it = it->next) {
    if (strcmp(it->string, "arrays") == 0)
      rc = kx_fail(err, KX_E_BAD_REQUEST,
                   "extra_json.arrays: arrays are described by the array list, not by extra "
                   "options");
    else if (put_item(hdr, it->string, it) < 0)
      rc = kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  }
  cJSON_Delete(extra);
  return rc;
}

cJSON *kxc_build_export(const kx_client_array *arrays, int n_arrays, const kx_export_opts *o,
                        const char *fallback_token, struct iovec *pieces, uint64_t *payload_len,
                        kx_error *err) {
  if (o == NULL || o->output == NULL) {
    kx_fail(err, KX_E_BAD_REQUEST, "output: no output stem given");
    return NULL;
  }
  if (n_arrays < 0 || (n_arrays > 0 && arrays == NULL)) {
    kx_fail(err, KX_E_BAD_REQUEST, "arrays: bad array list");
    return NULL;
  }
  cJSON *hdr = cJSON_CreateObject();
  if (hdr == NULL) {
    kx_fail(err, KX_E_INTERNAL, "client: out of memory");
    return NULL;
  }
  int bad = add_string(hdr, "op", "export") < 0;
  if (o->id != NULL)
    bad |= add_string(hdr, "id", o->id) < 0;
  if (o->skeleton != NULL)
    bad |= add_string(hdr, "skeleton", o->skeleton) < 0;
  if (o->model != NULL)
    bad |= add_string(hdr, "model", o->model) < 0;
  if (o->fps > 0)
    bad |= cJSON_AddNumberToObject(hdr, "fps", o->fps) == NULL;
  bad |= add_string(hdr, "output", o->output) < 0;
  if (o->formats != NULL && o->n_formats >= 0) {
    cJSON *f = cJSON_AddArrayToObject(hdr, "formats");
    bad |= f == NULL;
    for (int i = 0; f != NULL && i < o->n_formats; i++) {
      cJSON *s = cJSON_CreateString(o->formats[i] ? o->formats[i] : "");
      bad |= s == NULL || !cJSON_AddItemToArray(f, s);
    }
  }
  bad |= cJSON_AddBoolToObject(hdr, "overwrite", o->overwrite != 0) == NULL;
  bad |= cJSON_AddBoolToObject(hdr, "compress", o->compress != 0) == NULL;
  const char *token = o->token != NULL ? o->token : fallback_token;
  if (token != NULL)
    bad |= add_string(hdr, "token", token) < 0;
  if (bad) {
    cJSON_Delete(hdr);
    kx_fail(err, KX_E_INTERNAL, "client: out of memory");
    return NULL;
  }
  if (build_arrays(hdr, arrays, n_arrays, pieces, payload_len, err) < 0 ||
      (o->extra_json != NULL && merge_extra(hdr, o->extra_json, err) < 0)) {
    cJSON_Delete(hdr);
    return NULL;
  }
  return hdr;
}

int kx_client_export_header(const kx_client_array *arrays, int n_arrays, const kx_export_opts *opts,
                            char **json, uint64_t *payload_len, kx_error *err) {
  *json = NULL;
  uint64_t plen = 0;
  cJSON *hdr = kxc_build_export(arrays, n_arrays, opts, NULL, NULL, &plen, err);
  if (hdr == NULL)
    return -1;
  *json = kxc_json_print(hdr, 0);
  cJSON_Delete(hdr);
  if (*json == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  if (payload_len != NULL)
    *payload_len = plen;
  return 0;
}
