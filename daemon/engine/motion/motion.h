/* A validated, normalised motion of one sample, on the export skeleton (somaskel77 for
 * SOMA input, else the input skeleton). Exporters read only this; the builder makes it
 * from plain arrays, whoever read them (a request, a file, a test). */
#ifndef KX_MOTION_H
#define KX_MOTION_H

#include <stddef.h>
#include <stdint.h>

#include "motion/arrays.h"
#include "common/kx_error.h"
#include "common/kx_rates.h"
#include "motion/skeleton.h"

/* Resampling makes at most this many times the frames it is given (a memory bound). */
#define KX_RESAMPLE_MAX_RATIO 8

/* Rotation check tolerance: max |(RᵀR - I)_ij| and |det R - 1|. */
#define KX_ROTATION_TOLERANCE 1e-3

/* Per-frame scratch in double lives on the stack; every Kimodo skeleton is far below. */
#define KX_MOTION_MAX_JOINTS 128
#define KX_MOTION_MAX_ARRAYS 32 /* arrays one sample may have */

/* An array passed through to the Kimodo NPZ (one sample's slice). */
typedef struct kx_extra_array {
  char name[KX_NAME_MAX];
  kx_dtype dtype; /* KX_DT_F4 (f8 input is converted), KX_DT_B1 or KX_DT_U1 */
  int ndim;
  uint64_t shape[KX_MAX_DIMS];
  void *data; /* owned by the motion */
  size_t nbytes;
} kx_extra_array;

typedef struct kx_motion {
  const kx_skeleton *skel; /* export skeleton */
  kx_skel_id input_skeleton;
  int sample; /* index in the batch */
  int T, J;
  double fps;
  /* Always present, float32, C order */
  float *local_rot_mats;  /* [T,J,3,3] */
  float *global_rot_mats; /* [T,J,3,3] */
  float *posed_joints;    /* [T,J,3] */
  float *root_positions;  /* [T,3] */
  /* NULL when not given */
  uint8_t *foot_contacts;     /* [T,contacts_width], 0/1 */
  float *smooth_root_pos;     /* [T,3] */
  float *global_root_heading; /* [T,2] */
  /* 4: [L_heel, L_toe, R_heel, R_toe]; 6: the newer Kimodo's SOMA, [L_heel, L_toe,
   * L_toe_end, R_heel, R_toe, R_toe_end] (toe ends copy the toe bases). Derived contacts
   * keep the width the motion came with. */
  int contacts_width;
  int n_extras;
  kx_extra_array *extras;
  /* Not NULL when local_rot_mats, global_rot_mats and posed_joints lie in this one
   * allocation (SOMA 30 -> 77); kx_motion_free frees it once. NULL: each is its own. */
  void *block;
  /* [T,J,3,3] Kimodo's own float32 locals where local_rot_mats (derived in double) may
   * differ from them by a rounding: SOMA 30 joints given as globals only. In block, NULL
   * otherwise; the BVH exporter reads it to print Kimodo's digits. */
  const float *kimodo_local;
  /* Which of Kimodo's BVH writers to follow (kx_motion_input.bvh_from_globals). */
  int bvh_from_globals;
  /* 1: global_rot_mats and posed_joints were computed from local_rot_mats and
   * root_positions as they are (recomputing them would give the same bits) */
  int frames_derived;
  /* [T,29] or NULL: each G1 hinge's angle (kx_g1_hinge_angle_of) of local_rot_mats as they
   * are, under rule hinge_rule, as the G1 CSV readers found them while building the rotations
   * (so the CSV and tracker exporters need not recompute them); with g1_angles_as_read the
   * file's own, within float32 rounding of that; freed with the frames. */
  double *hinge_angles;
  int hinge_rule;
  /* 1: a G1 motion of only what the tracker reads (a G1 CSV read with g1_tracker_only):
   * root_positions, root_rot_mats and hinge_angles; local_rot_mats, global_rot_mats and
   * posed_joints are NULL. Only a format with angles_only may be given it, never resampled
   * or completed: convert, the one caller that asks for it, checks both. */
  int angles_only;
  float *root_rot_mats; /* [T,3,3] with angles_only: the root's rotation (local = global) */
} kx_motion;

/* foot_contacts' values per frame: 4 unless the motion came with 6. */
static inline int kx_motion_contacts_width(const kx_motion *m) {
  return m->contacts_width == 6 ? 6 : 4;
}

/* What the builder reads: one sample's arrays (any subset of Kimodo's, with
 * local_rot_mats or global_rot_mats among them, plus pass-through arrays) on the input
 * skeleton, T frames each. */
typedef struct kx_motion_input {
  kx_skel_id skeleton;
  int T;
  double fps;
  int sample; /* the sample's index in its batch, for messages and kx_motion.sample */
  int n_arrays;
  const kx_array_view *arrays;
  /* BVH angles as Kimodo's generate.py makes them, from the global rotations (the daemon,
   * which takes the place of generate.py); 0: kimodo_convert's, from the local rotations
   * as stored (`convert`). */
  int bvh_from_globals;
  /* 1: SOMA 30 given as globals alone is built without its 77-joint global_rot_mats and
   * posed_joints (allocated, left unset; frames_derived 0, so a resample remakes them): the
   * one caller, convert, asks for it only when no format due reads them (reads_frames). */
  int frames_unused;
} kx_motion_input;

/* Validates the arrays (shapes against T and the skeleton, dtypes, values finite, rotations
 * are rotations, booleans 0/1) and normalises them: local <-> global derived, root_positions
 * and posed_joints defaulted, SOMA 30 joints converted to 77. Errors name array, sample,
 * frame and joint. The motion owns its buffers; free with kx_motion_free. */
int kx_motion_build(const kx_motion_input *in, kx_motion *out, kx_error *err);
/* The same for rotations an importer made itself from finite angles (the G1 CSV readers):
 * rotations by construction, so each is not checked again (values still must be finite). */
int kx_motion_build_made(const kx_motion_input *in, kx_motion *out, kx_error *err);
/* As kx_motion_build, with SOMA 30 -> 77's frames made in chunks through par, which runs
 * task(arg, i) for every i in [0, n), some at once on other threads, and returns when all
 * have returned (each frame's bits do not depend on the chunks). */
typedef void (*kx_motion_par_fn)(void *par_ctx, int n, void (*task)(void *arg, int i), void *arg);
int kx_motion_build_par(const kx_motion_input *in, kx_motion_par_fn par, void *par_ctx,
                        kx_motion *out, kx_error *err);
void kx_motion_free(kx_motion *m);
/* Frees the rotation and position arrays only (for code that replaces them). */
void kx_motion_free_frames(kx_motion *m);
/* An upper bound of the bytes kx_motion_build allocates for one sample of these arrays
 * (their shapes and dtypes; data is not read) on that input skeleton, T frames: the
 * float32 copies and the normalised motion. UINT64_MAX when a shape overflows. */
uint64_t kx_motion_build_bytes(kx_skel_id skeleton, uint64_t T, int n, const kx_array_view *arrays);

/* Hierarchy helpers on float32 [T,J,3,3] arrays (double internally). */
void kx_motion_global_from_local(const kx_skeleton *s, int T, const float *local, float *global);
void kx_motion_local_from_global(const kx_skeleton *s, int T, const float *global, float *local);
/* p[j] = p[parent] + G[parent] (n[j] - n[parent]); root at root[t] (or n[0] when NULL). */
void kx_motion_fk(const kx_skeleton *s, int T, const float *global, const float *root,
                  float *posed);

#endif
