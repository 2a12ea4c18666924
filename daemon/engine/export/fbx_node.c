/* Binary FBX records; see fbx_node.h. */
#include "export/fbx_node.h"

#include <libdeflate.h>
#include <stdlib.h>
#include <string.h>

_Static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "fbx_node.c writes host numbers");

static const char fbx_magic[23] = "Kaydara FBX Binary  \0\x1a"; /* and the literal's 0x00 */

/* The footer readers accept after the last record (as the FBX SDK writes it for the fixed
 * FileId and CreationTime of fbx.c): a 16-byte id, padding to 16 bytes, the version, 120
 * zeros and a 16-byte tail. */
static const uint8_t fbx_foot_id[16] = {0xfa, 0xbc, 0xab, 0x09, 0xd0, 0xc8, 0xd4, 0x66,
                                        0xb1, 0x76, 0xfb, 0x83, 0x1c, 0xf7, 0x26, 0x7e};
static const uint8_t fbx_foot_tail[16] = {0xf8, 0x5a, 0x8c, 0x6a, 0xde, 0xf5, 0xd9, 0x7e,
                                          0xec, 0xe9, 0x0c, 0xe3, 0x75, 0x8f, 0x29, 0x0b};

#define NULL_RECORD 13

/* Room for n more bytes; returns where they go, or NULL (failed set). */
static uint8_t *room(kx_fbx_w *w, size_t n) {
  if (w->failed)
    return NULL;
  if (w->len + n > w->cap) {
    size_t cap = w->cap ? w->cap : 4096;
    while (cap < w->len + n) cap *= 2;
    uint8_t *b = realloc(w->buf, cap);
    if (!b) {
      w->failed = 1;
      return NULL;
    }
    w->buf = b, w->cap = cap;
  }
  uint8_t *at = w->buf + w->len;
  w->len += n;
  return at;
}

static void put(kx_fbx_w *w, const void *p, size_t n) {
  uint8_t *at = n ? room(w, n) : NULL;
  if (at)
    memcpy(at, p, n);
}

static void put_u32(kx_fbx_w *w, uint32_t v) { put(w, &v, 4); }

static void patch_u32(kx_fbx_w *w, size_t at, uint64_t v) {
  if (v > UINT32_MAX)
    w->failed = 2;
  if (!w->failed) {
    uint32_t u = (uint32_t)v;
    memcpy(w->buf + at, &u, 4);
  }
}

void kx_fbx_w_init(kx_fbx_w *w, size_t reserve) {
  memset(w, 0, sizeof *w);
  if (reserve && (w->buf = malloc(reserve)) != NULL)
    w->cap = reserve;
  put(w, fbx_magic, sizeof fbx_magic);
  put_u32(w, KX_FBX_VERSION);
}

void kx_fbx_w_free(kx_fbx_w *w) {
  if (w->z)
    libdeflate_free_compressor(w->z);
  free(w->buf);
  memset(w, 0, sizeof *w);
}

/* The innermost open record's properties end here: its property byte count is final. */
static void close_props(kx_fbx_w *w) {
  if (w->depth == 0)
    return;
  if (!w->open[w->depth - 1].children) {
    w->open[w->depth - 1].children = 1;
    size_t at = w->open[w->depth - 1].start;
    patch_u32(w, at + 4, w->open[w->depth - 1].nprops);
    patch_u32(w, at + 8, w->len - w->open[w->depth - 1].props_start);
  }
}

void kx_fbx_begin(kx_fbx_w *w, const char *name, int always_null) {
  if (w->depth == KX_FBX_MAX_DEPTH) {
    abort(); /* fbx.c nests at most 5 deep */
  }
  if (w->depth > 0) {
    close_props(w);
    w->open[w->depth - 1].sentinel = 1;
  }
  const size_t n = strlen(name);
  w->open[w->depth].start = w->len;
  uint32_t zero[3] = {0, 0, 0};
  put(w, zero, sizeof zero);
  uint8_t nl = (uint8_t)n;
  put(w, &nl, 1);
  put(w, name, n);
  w->open[w->depth].props_start = w->len;
  w->open[w->depth].nprops = 0;
  w->open[w->depth].children = 0;
  w->open[w->depth].sentinel = always_null;
  w->depth++;
}

void kx_fbx_end(kx_fbx_w *w) {
  const int d = w->depth - 1;
  const int had_props = w->open[d].nprops > 0;
  if (!w->open[d].children) {
    patch_u32(w, w->open[d].start + 4, w->open[d].nprops);
    patch_u32(w, w->open[d].start + 8, w->len - w->open[d].props_start);
  }
  if (w->open[d].sentinel || !had_props) {
    uint8_t *z = room(w, NULL_RECORD);
    if (z)
      memset(z, 0, NULL_RECORD);
  }
  patch_u32(w, w->open[d].start, w->len);
  w->depth--;
}

static void prop(kx_fbx_w *w, char type, const void *p, size_t n) {
  w->open[w->depth - 1].nprops++;
  put(w, &type, 1);
  put(w, p, n);
}

void kx_fbx_i32(kx_fbx_w *w, int32_t v) { prop(w, 'I', &v, 4); }
void kx_fbx_i64(kx_fbx_w *w, int64_t v) { prop(w, 'L', &v, 8); }
void kx_fbx_f64(kx_fbx_w *w, double v) { prop(w, 'D', &v, 8); }
void kx_fbx_bool(kx_fbx_w *w, int v) {
  uint8_t b = v ? 1 : 0;
  prop(w, 'C', &b, 1);
}

static void sized(kx_fbx_w *w, char type, const void *p1, size_t n1, const void *p2, size_t n2) {
  const uint32_t n = (uint32_t)(n1 + n2);
  w->open[w->depth - 1].nprops++;
  put(w, &type, 1);
  put_u32(w, n);
  put(w, p1, n1);
  put(w, p2, n2);
}

void kx_fbx_str(kx_fbx_w *w, const char *s) { sized(w, 'S', s, strlen(s), NULL, 0); }
void kx_fbx_raw(kx_fbx_w *w, const void *data, uint32_t n) { sized(w, 'R', data, n, NULL, 0); }

void kx_fbx_name_class(kx_fbx_w *w, const char *name, const char *cls) {
  const size_t a = strlen(name), b = strlen(cls);
  char sep[2] = {0, 1};
  w->open[w->depth - 1].nprops++;
  char t = 'S';
  put(w, &t, 1);
  put_u32(w, (uint32_t)(a + 2 + b));
  put(w, name, a);
  put(w, sep, 2);
  put(w, cls, b);
}

/* Deflates n bytes (a zlib stream, libdeflate level 1) into the buffer's end; returns the
 * stream's length, 0 when it would not be shorter than the data (or on failure). */
static size_t deflate_into(kx_fbx_w *w, const void *data, size_t n) {
  if (!w->z && !(w->z = libdeflate_alloc_compressor(1))) {
    w->failed = 1;
    return 0;
  }
  const size_t at = w->len;
  if (!room(w, n))
    return 0;
  const size_t z = libdeflate_zlib_compress(w->z, data, n, w->buf + at, n - 1);
  w->len = at + z;
  return z;
}

void kx_fbx_array(kx_fbx_w *w, char type, const void *data, uint32_t n, size_t elem) {
  kx_fbx_array_as(w, type, data, n, elem, 1);
}

void kx_fbx_array_as(kx_fbx_w *w, char type, const void *data, uint32_t n, size_t elem,
                     int try_deflate) {
  const size_t bytes = (size_t)n * elem;
  if (bytes > UINT32_MAX) {
    w->failed = 2;
    return;
  }
  w->open[w->depth - 1].nprops++;
  put(w, &type, 1);
  put_u32(w, n);
  const size_t head = w->len;
  put_u32(w, 1);
  put_u32(w, 0);
  /* deflated when that is shorter; small arrays are stored, as the FBX SDK does */
  const size_t z = try_deflate && bytes > KX_FBX_RAW_ARRAY_MAX ? deflate_into(w, data, bytes) : 0;
  if (w->failed)
    return;
  if (z) {
    patch_u32(w, head + 4, z);
    return;
  }
  patch_u32(w, head, 0);
  patch_u32(w, head + 4, bytes);
  put(w, data, bytes);
}

void kx_fbx_repeat(kx_fbx_w *w, size_t at, size_t n) {
  if (!room(w, n))
    return;
  memcpy(w->buf + w->len - n, w->buf + at, n);
  w->open[w->depth - 1].nprops++;
}

void kx_fbx_node_i32(kx_fbx_w *w, const char *name, int32_t v) {
  kx_fbx_begin(w, name, 0);
  kx_fbx_i32(w, v);
  kx_fbx_end(w);
}

void kx_fbx_node_i64(kx_fbx_w *w, const char *name, int64_t v) {
  kx_fbx_begin(w, name, 0);
  kx_fbx_i64(w, v);
  kx_fbx_end(w);
}

void kx_fbx_node_f64(kx_fbx_w *w, const char *name, double v) {
  kx_fbx_begin(w, name, 0);
  kx_fbx_f64(w, v);
  kx_fbx_end(w);
}

void kx_fbx_node_str(kx_fbx_w *w, const char *name, const char *v) {
  kx_fbx_begin(w, name, 0);
  kx_fbx_str(w, v);
  kx_fbx_end(w);
}

static void p_head(kx_fbx_w *w, const char *name, const char *type, const char *label,
                   const char *flags) {
  kx_fbx_begin(w, "P", 0);
  kx_fbx_str(w, name);
  kx_fbx_str(w, type);
  kx_fbx_str(w, label);
  kx_fbx_str(w, flags);
}

void kx_fbx_p_int(kx_fbx_w *w, const char *name, const char *type, int32_t v) {
  p_head(w, name, type, strcmp(type, "int") == 0 ? "Integer" : "", "");
  kx_fbx_i32(w, v);
  kx_fbx_end(w);
}

void kx_fbx_p_double(kx_fbx_w *w, const char *name, const char *type, const char *label,
                     const char *flags, double v) {
  p_head(w, name, type, label, flags);
  kx_fbx_f64(w, v);
  kx_fbx_end(w);
}

void kx_fbx_p_time(kx_fbx_w *w, const char *name, int64_t v) {
  p_head(w, name, "KTime", "Time", "");
  kx_fbx_i64(w, v);
  kx_fbx_end(w);
}

void kx_fbx_p_str(kx_fbx_w *w, const char *name, const char *v) {
  p_head(w, name, "KString", "", "");
  kx_fbx_str(w, v);
  kx_fbx_end(w);
}

void kx_fbx_p_vec3(kx_fbx_w *w, const char *name, const char *type, const char *label,
                   const char *flags, const double v[3]) {
  p_head(w, name, type, label, flags);
  for (int k = 0; k < 3; k++) kx_fbx_f64(w, v[k]);
  kx_fbx_end(w);
}

void kx_fbx_connect(kx_fbx_w *w, int64_t child, int64_t parent, const char *prop) {
  kx_fbx_begin(w, "C", 0);
  kx_fbx_str(w, prop ? "OP" : "OO");
  kx_fbx_i64(w, child);
  kx_fbx_i64(w, parent);
  if (prop)
    kx_fbx_str(w, prop);
  kx_fbx_end(w);
}

int kx_fbx_w_finish(kx_fbx_w *w, kx_error *err) {
  uint8_t *z = room(w, NULL_RECORD);
  if (z)
    memset(z, 0, NULL_RECORD);
  put(w, fbx_foot_id, sizeof fbx_foot_id);
  put_u32(w, 0);
  size_t pad = ((w->len + 15) & ~(size_t)15) - w->len;
  uint8_t zeros[120] = {0};
  put(w, zeros, pad ? pad : 16);
  put_u32(w, KX_FBX_VERSION);
  put(w, zeros, sizeof zeros);
  put(w, fbx_foot_tail, sizeof fbx_foot_tail);
  if (w->failed == 2 || (!w->failed && w->len > UINT32_MAX))
    return kx_fail(err, KX_E_TOO_LARGE, "fbx: the file exceeds FBX 7.4's 4 GiB offsets");
  if (w->failed)
    return kx_fail(err, KX_E_INTERNAL, "fbx: out of memory");
  return 0;
}
