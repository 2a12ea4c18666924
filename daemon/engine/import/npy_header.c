/* The header of an .npy member: magic, version, and the header dict parsed by a small
 * literal parser (no eval), every length checked against the bytes there are. */
#include "import/npy_header.h"

#include <string.h>

static uint16_t rd16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }

static uint32_t rd32(const uint8_t *p) {
  return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static int bad(kx_error *err, const char *fmt, const char *a) {
  return kx_fail(err, KX_E_BAD_REQUEST, fmt, a);
}

typedef struct hdr_parser {
  const char *s;
  size_t n, i;
} hdr_parser;

static void skip_ws(hdr_parser *h) {
  while (h->i < h->n &&
         (h->s[h->i] == ' ' || h->s[h->i] == '\t' || h->s[h->i] == '\n' || h->s[h->i] == '\r'))
    h->i++;
}

static int eat(hdr_parser *h, char c) {
  skip_ws(h);
  if (h->i < h->n && h->s[h->i] == c) {
    h->i++;
    return 1;
  }
  return 0;
}

/* A quoted Python string without escapes into out[cap]. */
static int parse_str(hdr_parser *h, char *out, size_t cap) {
  skip_ws(h);
  if (h->i >= h->n || (h->s[h->i] != '\'' && h->s[h->i] != '"'))
    return -1;
  char q = h->s[h->i++];
  size_t k = 0;
  while (h->i < h->n && h->s[h->i] != q) {
    char c = h->s[h->i++];
    if (c == '\\' || c == '\0' || k + 1 >= cap)
      return -1;
    out[k++] = c;
  }
  if (h->i >= h->n)
    return -1;
  h->i++;
  out[k] = '\0';
  return 0;
}

static int parse_word(hdr_parser *h, const char *w) {
  skip_ws(h);
  size_t n = strlen(w);
  if (h->n - h->i < n || memcmp(h->s + h->i, w, n) != 0)
    return 0;
  h->i += n;
  return 1;
}

static int parse_uint(hdr_parser *h, uint64_t *v) {
  skip_ws(h);
  if (h->i >= h->n || h->s[h->i] < '0' || h->s[h->i] > '9')
    return -1;
  uint64_t x = 0;
  while (h->i < h->n && h->s[h->i] >= '0' && h->s[h->i] <= '9') {
    unsigned d = (unsigned)(h->s[h->i++] - '0');
    if (x > (UINT64_MAX - d) / 10)
      return -1;
    x = x * 10 + d;
  }
  *v = x;
  return 0;
}

/* Python tuple of ints: (), (5,), (2, 3), (2, 3,) */
static int parse_shape(hdr_parser *h, kx_npz_array *a) {
  if (!eat(h, '('))
    return -1;
  a->ndim = 0;
  if (eat(h, ')'))
    return 0;
  int trailing_comma = 0;
  for (;;) {
    if (a->ndim >= KX_MAX_DIMS)
      return -1;
    if (parse_uint(h, &a->shape[a->ndim]) < 0)
      return -1;
    a->ndim++;
    trailing_comma = eat(h, ',');
    if (eat(h, ')'))
      break;
    if (!trailing_comma)
      return -1;
  }
  /* "(5)" is the int 5 in Python, not a shape */
  return (a->ndim == 1 && !trailing_comma) ? -1 : 0;
}


int kx_npy_header_parse(const uint8_t *p, size_t n, const char *member, kx_npz_array *a,
                        size_t *data_off, kx_error *err) {
  if (n < 10 || memcmp(p, "\x93NUMPY", 6) != 0)
    return bad(err, "npz member '%s': not an .npy (bad magic)", member);
  size_t start, hl;
  if (p[6] == 1 && p[7] == 0) {
    start = 10;
    hl = rd16(p + 8);
  } else if ((p[6] == 2 || p[6] == 3) && p[7] == 0) {
    if (n < 12)
      return bad(err, "npz member '%s': truncated .npy header", member);
    start = 12;
    hl = rd32(p + 8);
  } else {
    return bad(err, "npz member '%s': unsupported .npy version", member);
  }
  if (hl > n - start)
    return bad(err, "npz member '%s': truncated .npy header", member);

  hdr_parser h = {(const char *)p + start, hl, 0};
  int have_descr = 0, have_fortran = 0, have_shape = 0;
  if (!eat(&h, '{'))
    return bad(err, "npz member '%s': .npy header is not a dict", member);
  while (!eat(&h, '}')) {
    char key[32];
    if (parse_str(&h, key, sizeof key) < 0 || !eat(&h, ':'))
      return bad(err, "npz member '%s': malformed .npy header dict", member);
    if (strcmp(key, "descr") == 0 && !have_descr) {
      if (parse_str(&h, a->descr, sizeof a->descr) < 0)
        return bad(err, "npz member '%s': descr is not a simple dtype string", member);
      have_descr = 1;
    } else if (strcmp(key, "fortran_order") == 0 && !have_fortran) {
      if (parse_word(&h, "True"))
        a->fortran_order = 1;
      else if (parse_word(&h, "False"))
        a->fortran_order = 0;
      else
        return bad(err, "npz member '%s': fortran_order is not True/False", member);
      have_fortran = 1;
    } else if (strcmp(key, "shape") == 0 && !have_shape) {
      if (parse_shape(&h, a) < 0)
        return bad(err, "npz member '%s': shape is not a tuple of ints", member);
      have_shape = 1;
    } else {
      return bad(err, "npz member '%s': unexpected or repeated key in .npy header", member);
    }
    if (!eat(&h, ',')) {
      if (!eat(&h, '}'))
        return bad(err, "npz member '%s': malformed .npy header dict", member);
      break;
    }
  }
  skip_ws(&h);
  if (h.i != h.n)
    return bad(err, "npz member '%s': trailing bytes after the .npy header dict", member);
  if (!have_descr || !have_fortran || !have_shape)
    return bad(err, "npz member '%s': .npy header lacks descr, fortran_order or shape", member);
  a->itemsize = kx_descr_itemsize(a->descr); /* byte order and layout: npy_native.c */
  if (a->itemsize == 0)
    return bad(err, "npz member '%s': unsupported dtype (need a simple dtype)", member);
  uint64_t nbytes = a->itemsize;
  for (int i = 0; i < a->ndim; i++) {
    if (a->shape[i] != 0 && nbytes > UINT64_MAX / a->shape[i])
      return bad(err, "npz member '%s': shape overflows", member);
    nbytes *= a->shape[i];
  }
  size_t off = start + hl;
  if (nbytes != (uint64_t)(n - off))
    return bad(err, "npz member '%s': data size does not match dtype and shape", member);
  a->nbytes = (size_t)nbytes;
  *data_off = off;
  return 0;
}
