/* A validated, normalised motion of one sample, on the export skeleton (somaskel77 for
 * SOMA input, else the input skeleton). Exporters read only this. */
#ifndef KX_MOTION_H
#define KX_MOTION_H

#include <stddef.h>
#include <stdint.h>

#include "kxp.h"
#include "skeleton.h"

/* Rotation check tolerance: max |(RᵀR - I)_ij| and |det R - 1|. */
#define KX_ROTATION_TOLERANCE 1e-3

typedef struct kx_export_options {
  int compress;            /* NPZ members deflated */
  int g1_projection_exact; /* G1 CSV: exact twist instead of Kimodo's rule */
  int csv_header;          /* G1 CSV: first line with column names */
  int amass_z_up;          /* AMASS: convert to z-up (default 1) */
  int n_betas;             /* 0: skeleton default */
  const float *betas;
} kx_export_options;

/* An array passed through to the Kimodo NPZ (one sample's slice). */
typedef struct kx_extra_array {
  char name[KX_NAME_MAX];
  kx_dtype dtype; /* KX_DT_F4 (f8 input is converted), KX_DT_B1 or KX_DT_U1 */
  int ndim;
  uint64_t shape[KX_MAX_DIMS];
  void *data;     /* owned by the motion */
  size_t nbytes;
} kx_extra_array;

typedef struct kx_motion {
  const kx_skeleton *skel; /* export skeleton */
  kx_skel_id input_skeleton;
  int sample;              /* index in the batch */
  int T, J;
  double fps;
  /* Always present, float32, C order */
  float *local_rot_mats;   /* [T,J,3,3] */
  float *global_rot_mats;  /* [T,J,3,3] */
  float *posed_joints;     /* [T,J,3] */
  float *root_positions;   /* [T,3] */
  /* NULL when not given */
  uint8_t *foot_contacts;  /* [T,4], 0/1 */
  float *smooth_root_pos;  /* [T,3] */
  float *global_root_heading; /* [T,2] */
  int n_extras;
  kx_extra_array *extras;
  kx_export_options opts;
  /* Not NULL when local_rot_mats, global_rot_mats and posed_joints lie in this one
   * allocation (SOMA 30 -> 77); kx_motion_free frees it once. NULL: each is its own. */
  void *block;
} kx_motion;

/* Validates sample `sample` of a parsed export request (values finite, rotations are
 * rotations, booleans 0/1) and normalises it: local <-> global derived, root_positions
 * and posed_joints defaulted, SOMA 30 joints converted to 77. Errors name array,
 * sample, frame and joint. The motion owns its buffers; free with kx_motion_free. */
int kx_motion_from_request(const kx_request *req, const uint8_t *payload, int sample,
                           kx_motion *out, kx_error *err);
void kx_motion_free(kx_motion *m);

/* Hierarchy helpers on float32 [T,J,3,3] arrays (double internally). */
void kx_motion_global_from_local(const kx_skeleton *s, int T, const float *local,
                                 float *global);
void kx_motion_local_from_global(const kx_skeleton *s, int T, const float *global,
                                 float *local);
/* p[j] = p[parent] + G[parent] (n[j] - n[parent]); root at root[t] (or n[0] when NULL). */
void kx_motion_fk(const kx_skeleton *s, int T, const float *global, const float *root,
                  float *posed);

#endif
