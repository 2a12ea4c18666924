/* bvh.c's text buffer and its helpers, shared with the hierarchy writer (bvh_header.c). */
#ifndef KX_BVH_OUT_H
#define KX_BVH_OUT_H

#include <stdlib.h>
#include <string.h>

#include "common/kx_error.h"
#include "export/numfmt.h"
#include "export/sink.h"
#include "motion/motion.h"

#define BVH_DECIMALS 6
#define BVH_CM 100.0

typedef struct bvh_out {
  kx_sink *sink; /* NULL: the buffer grows and holds the whole text (a part, bvh.h) */
  char *buf;
  size_t len, cap;
  int kimodo; /* numbers as Python's repr(round(v, 6)), else "%.6f" */
} bvh_out;

static inline int out_flush(bvh_out *o, kx_error *err) {
  if (o->len == 0 || !o->sink)
    return 0;
  size_t n = o->len;
  o->len = 0;
  return kx_sink_write(o->sink, o->buf, n, err);
}

/* Makes room for n more bytes. */
static inline int out_room(bvh_out *o, size_t n, kx_error *err) {
  if (o->len + n <= o->cap)
    return 0;
  if (o->sink)
    return out_flush(o, err);
  size_t cap = 2 * o->cap > o->len + n ? 2 * o->cap : o->len + n;
  char *b = realloc(o->buf, cap);
  if (!b)
    return kx_fail(err, KX_E_INTERNAL, "bvh: out of memory for %zu bytes of text", cap);
  o->buf = b, o->cap = cap;
  return 0;
}

static inline void out_mem(bvh_out *o, const char *s, size_t n) {
  memcpy(o->buf + o->len, s, n);
  o->len += n;
}

static inline void out_str(bvh_out *o, const char *s) { out_mem(o, s, strlen(s)); }

static inline void out_indent(bvh_out *o, int level) {
  for (int i = 0; i < level; i++) out_mem(o, "  ", 2);
}

static inline void out_num(bvh_out *o, double v) {
  o->len += o->kimodo ? kx_fmt_round6(v, o->buf + o->len)
                      : kx_fmt_fixed(v, BVH_DECIMALS, o->buf + o->len);
}

/* The HIERARCHY section of m's file on its skeleton (rest: the joints' rest positions, in
 * metres) and the MOTION lines before the frames; order[] gets the joints in file order. */
int kx_bvh_write_header(bvh_out *o, const kx_motion *m, const double (*rest)[3], int *order,
                        kx_error *err);

/* The joints in the file's order (kx_bvh_write_header's), without the text. */
int kx_bvh_joint_order(const kx_skeleton *s, int *order, kx_error *err);

#endif
