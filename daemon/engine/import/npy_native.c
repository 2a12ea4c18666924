#include "import/npy_native.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* Bytes swapped together: the element, a complex number's halves, a UCS-4 character. */
static size_t swap_unit(const kx_npz_array *a) {
  switch (a->descr[1]) {
  case 'f':
  case 'i':
  case 'u':
    return a->itemsize;
  case 'c':
    return a->itemsize / 2;
  case 'U':
    return 4;
  default:
    return 1;
  }
}

static void swap_bytes(uint8_t *p, size_t n, size_t unit) {
  for (size_t i = 0; i + unit <= n; i += unit)
    for (size_t k = 0; k < unit / 2; k++) {
      uint8_t t = p[i + k];
      p[i + k] = p[i + unit - 1 - k];
      p[i + unit - 1 - k] = t;
    }
}

/* C order from Fortran order: walks the C-order index and keeps its Fortran offset. */
static void to_c_order(const uint8_t *src, uint8_t *dst, const kx_npz_array *a) {
  uint64_t idx[KX_MAX_DIMS] = {0}, fstride[KX_MAX_DIMS];
  uint64_t count = 1;
  for (int k = 0; k < a->ndim; k++) {
    fstride[k] = count;
    count *= a->shape[k];
  }
  uint64_t f = 0;
  const size_t item = a->itemsize;
  for (uint64_t c = 0; c < count; c++) {
    memcpy(dst + c * item, src + f * item, item);
    for (int k = a->ndim - 1; k >= 0; k--) { /* next C index: the last axis moves first */
      f += fstride[k];
      if (++idx[k] < a->shape[k])
        break;
      f -= fstride[k] * a->shape[k];
      idx[k] = 0;
    }
  }
}

static int host_is_little(void) {
  const uint16_t one = 1;
  return *(const uint8_t *)&one == 1;
}

int kx_npy_make_native(kx_npz_array *a, kx_error *err) {
  if (a->descr[0] == '=') /* the writer's own order: ours only when it was little-endian */
    a->descr[0] = host_is_little() ? '<' : '>';
  if (a->descr[0] == '>') {
    swap_bytes(a->data, a->nbytes, swap_unit(a));
    a->descr[0] = '<';
  }
  if (!a->fortran_order)
    return 0;
  a->fortran_order = 0;
  if (a->ndim < 2 || a->nbytes == 0)
    return 0; /* one axis or nothing: the same bytes */
  uint8_t *c = malloc(a->nbytes);
  if (c == NULL)
    return kx_fail(err, KX_E_INTERNAL, "npz member '%s': out of memory", a->name);
  to_c_order(a->data, c, a);
  free(a->alloc);
  a->alloc = a->data = c;
  return 0;
}
