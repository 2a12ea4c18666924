/* .npz = zip of "<key>.npy" members; each member is an npy header followed by the array
 * bytes, passed to the zip writer as two pieces so the array is never copied. */
#include <string.h>

#include "export/npy.h"
#include "export/npz_writer.h"

#define NPZ_NAME_MAX 512

int kx_npz_begin(kx_npz_writer *w, kx_sink *sink, int compress, kx_error *err) {
  memset(w, 0, sizeof *w);
  w->compress = compress != 0;
  return kx_zip_begin(&w->zip, sink, err);
}

int kx_npz_add(kx_npz_writer *w, const char *key, const char *descr, int ndim,
               const uint64_t *shape, const void *data, size_t nbytes, kx_error *err) {
  size_t key_len = strlen(key);
  if (key_len == 0 || key_len + 5 > NPZ_NAME_MAX)
    return kx_fail(err, KX_E_INTERNAL, "npz: bad key length %zu", key_len);
  size_t itemsize = kx_npy_itemsize(descr);
  if (itemsize == 0)
    return kx_fail(err, KX_E_INTERNAL, "npz %s: unsupported dtype '%s'", key, descr);
  if (ndim < 0 || ndim > KX_MAX_DIMS || (ndim > 0 && shape == NULL))
    return kx_fail(err, KX_E_INTERNAL, "npz %s: bad ndim %d", key, ndim);
  uint64_t expect;
  if (kx_shape_bytes(ndim, shape, itemsize, &expect) < 0)
    return kx_fail(err, KX_E_INTERNAL, "npz %s: shape overflows", key);
  if (expect != (uint64_t)nbytes)
    return kx_fail(err, KX_E_INTERNAL, "npz %s: %zu data bytes for %s x %llu items", key, nbytes,
                   descr, (unsigned long long)(expect / itemsize));
  if (nbytes > 0 && data == NULL)
    return kx_fail(err, KX_E_INTERNAL, "npz %s: no data", key);

  uint8_t header[KX_NPY_HEADER_MAX];
  size_t hlen = kx_npy_header(header, sizeof header, descr, ndim, shape);
  if (hlen == 0)
    return kx_fail(err, KX_E_INTERNAL, "npz %s: cannot build the npy header", key);
  char name[NPZ_NAME_MAX];
  memcpy(name, key, key_len);
  memcpy(name + key_len, ".npy", 5);
  kx_zip_piece pieces[2] = {{header, hlen, 0}, {data, nbytes, w->data_stable}};
  return kx_zip_add(&w->zip, name, w->compress, pieces, 2, err);
}

int kx_npz_end(kx_npz_writer *w, kx_error *err) { return kx_zip_end(&w->zip, err); }

void kx_npz_release(kx_npz_writer *w) { kx_zip_release(&w->zip); }
