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

/* The text goes into room the sink hands out (kx_sink_room: formatted in place, or into
 * `own` as a bounce buffer where the sink has no reserve), BVH_OUT_ROOM bytes at a time:
 * more than a motion line of 77 joints (~6 KB), and a 150-frame SOMA file (348 KB) goes to
 * a file in two writev(2) rather than six (each write into a file also updates its times). */
#define BVH_OUT_ROOM (256u << 10)

typedef struct bvh_out {
  kx_sink *sink; /* NULL: `own` grows and holds the whole text (a part, bvh.h) */
  kx_sink_room room;
  char *buf; /* where the text goes: room's, or own */
  size_t len, cap;
  char *own;  /* malloc'd: the part's text or the bounce buffer */
  int kimodo; /* numbers as Python's repr(round(v, 6)), else "%.6f" */
} bvh_out;

/* o's text into sink's room, or (sink NULL) into cap bytes of its own that grow; -1 when out
 * of memory. */
static inline int out_init(bvh_out *o, kx_sink *sink, size_t cap, int kimodo) {
  *o = (bvh_out){.sink = sink, .kimodo = kimodo};
  if ((!sink || !sink->reserve) && !(o->own = malloc(sink ? BVH_OUT_ROOM : cap)))
    return -1; /* the whole text, or the bounce buffer */
  if (sink)
    kx_sink_room_init(&o->room, sink, o->own, BVH_OUT_ROOM);
  else
    o->buf = o->own, o->cap = cap;
  return 0;
}

/* The text so far to the sink; buf is then no longer valid until out_room. */
static inline int out_flush(bvh_out *o, kx_error *err) {
  if (!o->sink || !o->buf)
    return 0;
  size_t n = o->len;
  o->buf = NULL;
  o->len = o->cap = 0;
  return kx_sink_room_commit(&o->room, n, err);
}

/* Makes room for n more bytes (n <= BVH_OUT_ROOM with a sink). */
static inline int out_room(bvh_out *o, size_t n, kx_error *err) {
  if (o->len + n <= o->cap)
    return 0;
  if (o->sink) {
    if (out_flush(o, err) < 0 || !(o->buf = kx_sink_room_get(&o->room, BVH_OUT_ROOM, err)))
      return -1;
    o->cap = BVH_OUT_ROOM;
    return 0;
  }
  size_t cap = 2 * o->cap > o->len + n ? 2 * o->cap : o->len + n;
  char *b = realloc(o->own, cap);
  if (!b)
    return kx_fail(err, KX_E_INTERNAL, "bvh: out of memory for %zu bytes of text", cap);
  o->buf = o->own = b, o->cap = cap;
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
