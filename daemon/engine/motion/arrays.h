/* The motion arrays Kimodo defines, with their trailing shape after [B,]T, and the view of
 * one sample's array that the motion builder reads. Any other array name is passed
 * through to the Kimodo NPZ. */
#ifndef KX_ARRAYS_H
#define KX_ARRAYS_H

#include <stdint.h>

#include "common/kx_dtype.h"

typedef enum kx_array_kind {
  KX_ARRAY_ROTATION,   /* [T,J,3,3] rotation matrices, <f4/<f8 */
  KX_ARRAY_JOINTS,     /* [T,J,3] joint positions, <f4/<f8 */
  KX_ARRAY_FRAME,      /* [T,w] one float vector per frame, <f4/<f8 */
  KX_ARRAY_FRAME_BOOL, /* [T,w] booleans per frame, |b1/|u1 */
} kx_array_kind;

#define KX_KNOWN_J 0 /* in kx_known_array.rest: the skeleton's joint count */
typedef struct kx_known_array {
  const char *name;
  kx_array_kind kind;
  int per_joint; /* rest[0] is the joint count */
  int width;     /* values per frame (per joint when per_joint) */
  int nrest;     /* dimensions after [B,]T */
  int rest[3];
  int alt_width; /* > 0: the last axis may hold this many instead (foot_contacts [T,6]) */
} kx_known_array;

/* The width of array k for a last axis of `last` values: k->width, or k->alt_width when
 * that is allowed and given; 0 when neither. */
int kx_known_array_width(const kx_known_array *k, uint64_t last);

/* An array name as the protocol allows it, whoever read it (a request, an NPZ member):
 * 1 to KX_NAME_MAX - 1 characters of A-Z a-z 0-9 _ . - (so never a path, a control
 * character or an escape sequence in the files written). */
int kx_array_name_ok(const char *name);
#define KX_ARRAY_NAME_RULE "1 to 63 characters of A-Z a-z 0-9 _ . -"

/* The known array of that name, NULL for a pass-through name. */
const kx_known_array *kx_known_array_find(const char *name);

/* One sample's array in the caller's memory: C order, little-endian, any alignment. */
typedef struct kx_array_view {
  const char *name;
  kx_dtype dtype;
  int ndim;
  const uint64_t *shape; /* ndim entries, without a batch dimension */
  const void *data;
} kx_array_view;

#endif
