/* What an importer yields and the options every reader takes: the motions read from one
 * file, built through kx_motion_build (imported.c), for the readers and the entry point
 * (import.h) alike. */
#ifndef KX_IMPORT_IMPORTED_H
#define KX_IMPORT_IMPORTED_H

#include <stddef.h>
#include <stdint.h>

#include "common/kx_error.h"
#include "motion/g1_hinge.h"
#include "motion/motion.h"

typedef enum kx_import_format {
  KX_IMPORT_AUTO,   /* from the extension and the first bytes */
  KX_IMPORT_KIMODO, /* Kimodo NPZ */
  KX_IMPORT_BVH,    /* SOMA BVH */
  KX_IMPORT_CSV,    /* G1 MuJoCo qpos CSV */
  KX_IMPORT_AMASS,  /* AMASS NPZ (SMPL-X) */
  KX_IMPORT_COUNT
} kx_import_format;

typedef enum kx_bvh_rest {
  KX_BVH_REST_AUTO,     /* from the OFFSETs */
  KX_BVH_REST_BONES,    /* BONES-SEED rest pose (Kimodo's default BVH) */
  KX_BVH_REST_STANDARD, /* Kimodo's standard T-pose */
} kx_bvh_rest;

typedef enum kx_csv_rebuild {
  KX_CSV_REBUILD_HINGE,  /* the rotation on the hinge that g1_projection maps to the angle */
  KX_CSV_REBUILD_KIMODO, /* Kimodo's qpos_to_motion_dict as it is */
} kx_csv_rebuild;

typedef struct kx_import_options {
  kx_bvh_rest bvh_rest;
  int csv_xyzw;       /* root quaternion as x y z w instead of Kimodo's w x y z */
  kx_g1_rule g1_rule; /* the rule a CSV's hinge angles follow (its g1_projection) */
  kx_csv_rebuild csv_rebuild;
  int amass_y_up;    /* the AMASS file is already Y-up (no z-up transform) */
  double source_fps; /* > 0: the rate to assume instead of what the file says */
  /* 1: only formats that read a G1 motion's root and hinge angles will be written
   * (kx_format_desc.angles_only): the G1 CSV readers keep the file's angles as hinge_angles
   * and build the rotations in closed form (kx_g1_hinge_rotation_near), not to the bits
   * whose angles give the file's back (what the CSV and NPZ exporters need) */
  int g1_angles_as_read;
  /* 1 (with g1_angles_as_read): the tracker alone will read the motion, neither resampled
   * nor completed: a G1 CSV reader then keeps only the root and the hinge angles
   * (kx_motion.angles_only), no rotations of the joints */
  int g1_tracker_only;
  /* 1: no format due reads global_rot_mats or posed_joints beside kimodo_local
   * (kx_format_desc.reads_frames): a Kimodo NPZ of SOMA 30 globals is built without them
   * (kx_motion_input.frames_unused) */
  int frames_unused;
  /* Not NULL: bytes the whole command may still read (a CLI's --max-input), shared by every
   * file: a file over it, or an NPZ whose zip directory declares more, is refused
   * (too_large) before it is read in or inflated; what a file takes is subtracted. */
  uint64_t *input_left;
} kx_import_options;

/* Largest text file (BVH, CSV) read, and longest CSV line. */
#define KX_IMPORT_MAX_TEXT (256u << 20)
#define KX_IMPORT_MAX_LINE (64u << 10)
/* What one joint-frame of an imported motion takes once built (local rotations, kept
 * angles, then the motion's local and global rotations and positions): a reader checks
 * frames x joints x this against the command's input cap before it allocates. */
#define KX_IMPORT_BYTES_PER_JOINT_FRAME 160u

/* Most frames one imported motion may have. */
#define KX_IMPORT_MAX_FRAMES 10000000

/* What a file held: n motions (a Kimodo NPZ batch has several; the others one). */
typedef struct kx_imported {
  kx_import_format format;
  kx_skel_id skeleton; /* the input skeleton */
  int n;
  kx_motion *motions;
  /* what the reader took of the input cap (budget) for the memory it built the motions
   * in; kx_imported_free gives it back */
  uint64_t *budget;
  uint64_t reserved;
} kx_imported;

/* Frees the motions and gives back what they held of the input cap. */
void kx_imported_free(kx_imported *im);

/* Before a reader allocates n bytes: takes them of the command's input cap (none when
 * o->input_left is NULL), held by out until kx_imported_free. too_large "WHAT takes N
 * bytes, over the M left of the input limit" when they are not left. */
int kx_import_reserve(const kx_import_options *o, kx_imported *out, uint64_t n, const char *what,
                      kx_error *err);

/* What kx_import_one(_with) allocates for T frames of skeleton id beside the caller's
 * arrays: the motion kx_motion_build makes of local rotations and roots, extra_bytes of
 * pass-through arrays. */
uint64_t kx_import_one_bytes(kx_skel_id id, uint64_t T, uint64_t extra_bytes);

/* Builds the one motion of *out from local rotations [T,J,3,3] and roots [T,3] (float32,
 * owned by the caller) on skeleton id at fps. */
int kx_import_one(kx_skel_id id, int T, double fps, const float *local, const float *root,
                  kx_imported *out, kx_error *err);
/* The same for rotations the reader made itself from finite angles (kx_motion_build_made:
 * not checked again). */
int kx_import_one_made(kx_skel_id id, int T, double fps, const float *local, const float *root,
                       kx_imported *out, kx_error *err);
/* The same with up to 4 pass-through arrays (copied into the motion). */
int kx_import_one_with(kx_skel_id id, int T, double fps, const float *local, const float *root,
                       int n_extra, const kx_array_view *extra, kx_imported *out, kx_error *err);
/* Both: made rotations and pass-through arrays. */
int kx_import_one_made_with(kx_skel_id id, int T, double fps, const float *local, const float *root,
                            int n_extra, const kx_array_view *extra, kx_imported *out,
                            kx_error *err);

/* The one motion of *out as kx_motion.angles_only: T frames of g1skel34 at fps, root rotations
 * [T,3,3] and positions [T,3] (float32) and hinge angles [T,29] under rule, all three taken
 * over (set to NULL), whatever the result. */
int kx_import_angles_only(int T, double fps, float **root_rot, float **root, double **angles,
                          int rule, kx_imported *out, kx_error *err);

/* Whether a G1 CSV reader keeps only what the tracker reads (kx_motion.angles_only): its
 * local rotations are then the root's alone, [T,3,3]. */
static inline int kx_import_g1_lean(const kx_import_options *o) {
  return o->g1_tracker_only && o->g1_angles_as_read && o->csv_rebuild != KX_CSV_REBUILD_KIMODO;
}

/* A G1 CSV reader's arrays for up to cap rows: the local rotations (the root's alone with
 * kx_import_g1_lean), the root positions and, unless Kimodo's rebuild, the hinge angles. */
typedef struct kx_g1_rowbuf {
  float *local, *root;
  double *ang;
  int Jl; /* the rotations a row holds */
} kx_g1_rowbuf;
/* Reserves the budget of cap rows and the motion built of them, then allocates (what: the
 * message's "N rows"). -1 with *err; kx_g1_rowbuf_free in either case. */
int kx_g1_rowbuf_alloc(kx_g1_rowbuf *b, const kx_import_options *o, size_t cap, const char *what,
                       kx_imported *out, kx_error *err);
void kx_g1_rowbuf_free(kx_g1_rowbuf *b);

/* A G1 CSV reader's T rows into *out: with kx_import_g1_lean, the angles-only motion; else the
 * motion built from its made local rotations, the hinge angles [T,29] handed to it. The three
 * arrays stay the caller's to free (NULL once a motion owns them). */
int kx_import_g1_rows(const kx_import_options *o, int T, double fps, float **local, float **root,
                      double **angles, kx_imported *out, kx_error *err);

#endif
