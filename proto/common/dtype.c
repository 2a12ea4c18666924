/* numpy dtype strings; see kx_dtype.h. */
#include <string.h>

#include "common/kx_dtype.h"

static const char *const kx_dtype_names[KX_DT_COUNT] = {
    [KX_DT_F4] = "<f4", [KX_DT_F8] = "<f8", [KX_DT_B1] = "|b1", [KX_DT_U1] = "|u1"};
static const size_t kx_dtype_sizes[KX_DT_COUNT] = {
    [KX_DT_F4] = 4, [KX_DT_F8] = 8, [KX_DT_B1] = 1, [KX_DT_U1] = 1};

size_t kx_dtype_size(kx_dtype dt) {
  return ((int)dt >= 0 && dt < KX_DT_COUNT) ? kx_dtype_sizes[dt] : 0;
}

const char *kx_dtype_name(kx_dtype dt) {
  return ((int)dt >= 0 && dt < KX_DT_COUNT) ? kx_dtype_names[dt] : NULL;
}

kx_dtype kx_dtype_from_name(const char *name) {
  for (int i = 0; name != NULL && i < KX_DT_COUNT; i++)
    if (strcmp(kx_dtype_names[i], name) == 0)
      return (kx_dtype)i;
  return KX_DT_COUNT;
}

size_t kx_descr_itemsize(const char *d) {
  if (d == NULL || (d[0] != '<' && d[0] != '|' && d[0] != '>' && d[0] != '='))
    return 0;
  char kind = d[1];
  if (kind == '\0' || strchr("biufcUSV", kind) == NULL)
    return 0;
  if (d[2] < '1' || d[2] > '9')
    return 0;
  size_t n = 0;
  for (const char *p = d + 2; *p; p++) {
    if (*p < '0' || *p > '9' || n > 100000000)
      return 0;
    n = n * 10 + (size_t)(*p - '0');
  }
  return kind == 'U' ? n * 4 : n;
}

int kx_shape_bytes(int ndim, const uint64_t *shape, uint64_t itemsize, uint64_t *bytes) {
  *bytes = 0;
  for (int i = 0; i < ndim; i++)
    if (shape[i] == 0)
      return 0;
  uint64_t n = itemsize;
  for (int i = 0; i < ndim; i++)
    if (__builtin_mul_overflow(n, shape[i], &n))
      return -1;
  *bytes = n;
  return 0;
}
