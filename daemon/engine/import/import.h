/* Importers: a file in one of the formats the exporters write, read back to motions on
 * their skeleton (kx_motion_build validates what was read). One file per format:
 * kimodo_npz.c, bvh_read.c, csv_read.c, amass_read.c; text.c bounds text input. */
#ifndef KX_IMPORT_H
#define KX_IMPORT_H

#include <stddef.h>
#include <stdint.h>

#include "motion/g1_hinge.h"
#include "common/kx_error.h"
#include "motion/motion.h"
#include "import/npz_read.h"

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
  /* Not NULL: bytes the whole command may still read (a CLI's --max-input), shared by every
   * file: a file over it, or an NPZ whose zip directory declares more, is refused
   * (too_large) before it is read in or inflated; what a file takes is subtracted. */
  uint64_t *input_left;
} kx_import_options;

/* Largest text file (BVH, CSV) read, and longest CSV line. */
#define KX_IMPORT_MAX_TEXT (256u << 20)
#define KX_IMPORT_MAX_LINE (64u << 10)
/* Most frames one imported motion may have. */
#define KX_IMPORT_MAX_FRAMES 10000000

/* What a file held: n motions (a Kimodo NPZ batch has several; the others one). */
typedef struct kx_imported {
  kx_import_format format;
  kx_skel_id skeleton; /* the input skeleton */
  int n;
  kx_motion *motions;
} kx_imported;

/* "npz", "bvh", "csv", "amass"; NULL for AUTO/out of range. */
const char *kx_import_format_name(kx_import_format f);
kx_import_format kx_import_format_from_name(const char *name); /* COUNT when unknown */

/* The format of a file from its name and first bytes; COUNT when none fits. */
kx_import_format kx_import_detect(const char *path, const uint8_t *head, size_t n);

/* Reads path (format AUTO: detected). Errors start with "PATH: " and name the line, key or
 * joint at fault. Free with kx_imported_free. */
int kx_import_file(const char *path, kx_import_format format, const kx_import_options *opts,
                   kx_imported *out, kx_error *err);
void kx_imported_free(kx_imported *im);

/* The readers, on what is already in memory. */
int kx_import_kimodo_npz(const kx_npz *z, const kx_import_options *o, kx_imported *out,
                         kx_error *err);
int kx_import_amass(const kx_npz *z, const kx_import_options *o, kx_imported *out, kx_error *err);
int kx_import_bvh(const char *text, size_t len, const kx_import_options *o, kx_imported *out,
                  kx_error *err);
int kx_import_csv(const char *text, size_t len, const kx_import_options *o, kx_imported *out,
                  kx_error *err);

/* Builds the one motion of *out from local rotations [T,J,3,3] and roots [T,3] (float32,
 * owned by the caller) on skeleton id at fps. */
int kx_import_one(kx_skel_id id, int T, double fps, const float *local, const float *root,
                  kx_imported *out, kx_error *err);
/* The same with up to 4 pass-through arrays (copied into the motion). */
int kx_import_one_with(kx_skel_id id, int T, double fps, const float *local, const float *root,
                       int n_extra, const kx_array_view *extra, kx_imported *out, kx_error *err);

#endif
