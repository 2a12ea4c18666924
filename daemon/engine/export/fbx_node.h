/* Binary FBX 7.4 records built in one growing buffer (the layout as the Blender FBX add-on's
 * reader and writer describe it):
 *   file    = "Kaydara FBX Binary  \0" 0x1a 0x00, uint32 version, top-level records,
 *             a null record (13 zero bytes), the footer;
 *   record  = uint32 end offset (absolute), uint32 property count, uint32 property bytes,
 *             uint8 name length, name, properties, child records, and a null record when
 *             it has children or no property;
 *   property= type byte, then: C bool (1 byte), I int32, L int64, D double, S string and
 *             R raw (uint32 length, bytes), arrays f d i l (uint32 count, uint32 encoding,
 *             uint32 byte length, data; encoding 1 = zlib stream, 0 = raw: arrays over
 *             128 bytes are deflated unless that does not make them shorter).
 * Every number little-endian. A record's end offset is patched when it closes; an out of
 * memory condition is kept and reported once by kx_fbx_w_finish. */
#ifndef KX_FBX_NODE_H
#define KX_FBX_NODE_H

#include <stddef.h>
#include <stdint.h>

#include "common/kx_error.h"

#define KX_FBX_VERSION 7400
#define KX_FBX_MAX_DEPTH 8
#define KX_FBX_RAW_ARRAY_MAX 128 /* arrays up to this many bytes are stored, not deflated */

typedef struct kx_fbx_w {
  uint8_t *buf;
  size_t len, cap;
  int failed;                      /* out of memory, or a size over FBX 7.4's 32-bit offsets */
  int depth;                       /* open records */
  struct libdeflate_compressor *z; /* reused for every deflated array */
  struct {
    size_t start;       /* offset of the record's end-offset field */
    size_t props_start; /* where its properties begin */
    uint32_t nprops;
    int children; /* a child was opened (properties are then closed) */
    int sentinel; /* write a null record even without children */
  } open[KX_FBX_MAX_DEPTH];
} kx_fbx_w;

/* Starts the buffer with the header; `reserve` bytes are allocated up front. */
void kx_fbx_w_init(kx_fbx_w *w, size_t reserve);
void kx_fbx_w_free(kx_fbx_w *w);

/* A record; `always_null` asks for the null record even when it has no child (readers
 * expect it after AnimationStack and AnimationLayer). */
void kx_fbx_begin(kx_fbx_w *w, const char *name, int always_null);
void kx_fbx_end(kx_fbx_w *w);

void kx_fbx_i32(kx_fbx_w *w, int32_t v);
void kx_fbx_i64(kx_fbx_w *w, int64_t v);
void kx_fbx_f64(kx_fbx_w *w, double v);
void kx_fbx_bool(kx_fbx_w *w, int v);
void kx_fbx_str(kx_fbx_w *w, const char *s);
/* "name\x00\x01Class", how FBX stores an object's name and class in one string. */
void kx_fbx_name_class(kx_fbx_w *w, const char *name, const char *cls);
void kx_fbx_raw(kx_fbx_w *w, const void *data, uint32_t n);
/* Arrays: type 'f' float, 'd' double, 'i' int32, 'l' int64; n elements of `elem` bytes. */
void kx_fbx_array(kx_fbx_w *w, char type, const void *data, uint32_t n, size_t elem);
/* The same, stored without trying deflate when !try_deflate (data known not to shrink). */
void kx_fbx_array_as(kx_fbx_w *w, char type, const void *data, uint32_t n, size_t elem,
                     int try_deflate);
/* Repeats the property written at buf[at, at + n) (offsets from before it, e.g. w->len
 * then): the same key times for every curve are deflated once. */
void kx_fbx_repeat(kx_fbx_w *w, size_t at, size_t n);

/* Shorthands: a record holding one value. */
void kx_fbx_node_i32(kx_fbx_w *w, const char *name, int32_t v);
void kx_fbx_node_i64(kx_fbx_w *w, const char *name, int64_t v);
void kx_fbx_node_f64(kx_fbx_w *w, const char *name, double v);
void kx_fbx_node_str(kx_fbx_w *w, const char *name, const char *v);

/* Properties70 entries: P "name" "type" "label" "flags" values. */
void kx_fbx_p_int(kx_fbx_w *w, const char *name, const char *type, int32_t v);
void kx_fbx_p_double(kx_fbx_w *w, const char *name, const char *type, const char *label,
                     const char *flags, double v);
void kx_fbx_p_time(kx_fbx_w *w, const char *name, int64_t v);
void kx_fbx_p_str(kx_fbx_w *w, const char *name, const char *v);
void kx_fbx_p_vec3(kx_fbx_w *w, const char *name, const char *type, const char *label,
                   const char *flags, const double v[3]);

/* A connection C "OO" child parent, or C "OP" child parent "property". */
void kx_fbx_connect(kx_fbx_w *w, int64_t child, int64_t parent, const char *prop);

/* Closes the top level (null record) and appends the footer. Returns 0, or -1 with *err
 * (out of memory, or over 4 GiB). */
int kx_fbx_w_finish(kx_fbx_w *w, kx_error *err);

#endif
