/* .npy headers exactly as numpy 1.24 (np.lib.format._write_array_header) writes them, so
 * our files are byte-identical to np.savez output:
 *   dict text "{'descr': ..., 'fortran_order': False, 'shape': (...), }"
 *   + (ndim > 0) 21 - len(repr(shape[0])) spaces of growth room (GROWTH_AXIS_MAX_DIGITS)
 *   + padding spaces and '\n' so magic..'\n' is a multiple of 64 — numpy pads a full 64
 *     when the text already ends on a boundary (padlen = 64 - (len % 64)).
 * Version 1.0 (u16 length) only: numpy switches to 2.0 past 65535 header bytes, which
 * takes thousands of dimensions; our arrays have at most KX_MAX_DIMS, so such a header is
 * refused instead. */
#include <string.h>

#include "common/kx_dtype.h"
#include "export/npy.h"

#define NPY_GROWTH_AXIS_MAX_DIGITS 21

size_t kx_npy_itemsize(const char *descr) {
  /* what the writers write: little-endian floats, int64 and UTF-32 text, bytes, booleans */
  static const char *const written[] = {"<f4", "<f8", "<i8", "|b1", "|u1"};
  if (descr == NULL)
    return 0;
  for (size_t i = 0; i < sizeof written / sizeof written[0]; i++)
    if (strcmp(descr, written[i]) == 0)
      return kx_descr_itemsize(descr);
  return strncmp(descr, "<U", 2) == 0 ? kx_descr_itemsize(descr) : 0;
}

static int u64_digits(uint64_t v) {
  int d = 1;
  while (v >= 10) {
    v /= 10;
    d++;
  }
  return d;
}

/* Appends formatted text at *pos; returns -1 when it does not fit. */
static int put(uint8_t *out, size_t cap, size_t *pos, const char *s, size_t n) {
  if (n > cap - *pos)
    return -1;
  memcpy(out + *pos, s, n);
  *pos += n;
  return 0;
}

static int put_str(uint8_t *out, size_t cap, size_t *pos, const char *s) {
  return put(out, cap, pos, s, strlen(s));
}

/* The digits by hand: snprintf's format parsing was most of a stored NPZ's CPU time
 * besides the CRC (about 16k instructions for a motion's seven headers). */
static int put_u64(uint8_t *out, size_t cap, size_t *pos, uint64_t v) {
  char buf[20];
  int n = u64_digits(v);
  for (int i = n - 1; i >= 0; i--, v /= 10) buf[i] = (char)('0' + v % 10);
  return put(out, cap, pos, buf, (size_t)n);
}

size_t kx_npy_header(uint8_t *out, size_t cap, const char *descr, int ndim, const uint64_t *shape) {
  if (kx_npy_itemsize(descr) == 0 || ndim < 0 || cap < 12)
    return 0;
  /* The dict goes after the 10-byte prefix: magic, version 1.0, u16 length. */
  size_t pos = 10;
  if (put_str(out, cap, &pos, "{'descr': '") < 0 || put_str(out, cap, &pos, descr) < 0 ||
      put_str(out, cap, &pos, "', 'fortran_order': False, 'shape': (") < 0)
    return 0;
  for (int i = 0; i < ndim; i++) {
    if (i > 0 && put_str(out, cap, &pos, ", ") < 0)
      return 0;
    if (put_u64(out, cap, &pos, shape[i]) < 0)
      return 0;
  }
  if (ndim == 1 && put_str(out, cap, &pos, ",") < 0) /* Python's 1-tuple: (5,) */
    return 0;
  if (put_str(out, cap, &pos, "), }") < 0)
    return 0;
  size_t text = pos - 10;
  if (ndim > 0)
    text += (size_t)(NPY_GROWTH_AXIS_MAX_DIGITS - u64_digits(shape[0]));

  size_t hlen = text + 1; /* with the final '\n' */
  size_t padlen = KX_NPY_ALIGN - (10 + hlen) % KX_NPY_ALIGN;
  size_t total = 10 + hlen + padlen;
  if (hlen + padlen > 0xFFFF || total > cap) /* past 0xFFFF numpy would need version 2.0 */
    return 0;
  memset(out + pos, ' ', total - 1 - pos);
  out[total - 1] = '\n';

  memcpy(out, "\x93NUMPY\x01\x00", 8);
  out[8] = (uint8_t)(hlen + padlen);
  out[9] = (uint8_t)((hlen + padlen) >> 8);
  return total;
}
