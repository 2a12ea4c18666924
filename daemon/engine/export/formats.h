/* The table of export formats: adding a format is one exporter file and one row in
 * formats.c; a row names the options its exporter reads (options.h).
 * Rule: a format whose export_fn is NULL is named by the protocol but not implemented; a
 * request naming it gets unsupported_format, and it is never a default (whatever its
 * `defaults` bits say). A format asked for a skeleton outside `skeletons` is
 * unsupported_format too. */
#ifndef KX_FORMATS_H
#define KX_FORMATS_H

#include "motion/motion.h"
#include "export/options.h"
#include "export/sink.h"

#define KX_MAX_FORMATS 8
#define KX_FORMAT_NAME_MAX 16

/* Writes one sample in one format; the options are the request's whole set (the exporter
 * reads those of its row). Returns 0, or -1 with *err set; never called on an invalid
 * motion. */
typedef int (*kx_export_fn)(const kx_motion *m, const kx_option_set *opts, kx_sink *sink,
                            kx_error *err);

#define KX_SKEL_BIT(id) (1u << (id))
#define KX_SKEL_SOMA_BITS (KX_SKEL_BIT(KX_SKEL_SOMA30) | KX_SKEL_BIT(KX_SKEL_SOMA77))

typedef struct kx_format_desc {
  const char *name;       /* as in the request: "npz", "bvh", "csv", "amass", "glb", "fbx", ... */
  unsigned skeletons;     /* KX_SKEL_BIT set of input skeletons it applies to */
  unsigned defaults;      /* skeletons for which it is written when formats is absent */
  kx_export_fn export_fn; /* NULL: named by the protocol but not implemented yet */
  /* naming, see proto/PROTOCOL.md: one sample "<stem><single_suffix>",
   * several "<stem>/<multi_prefix or base_>NN<multi_ext>"; a stem ending in any format's
   * multi_ext has it dropped */
  const char *single_suffix;            /* ".npz", "_amass.npz" */
  const char *multi_prefix;             /* NULL: "<basename>_"; "amass_" */
  const char *multi_ext;                /* ".npz" */
  const kx_option_desc *const *options; /* NULL-terminated; NULL: none */
  /* bytes per frame the exporter allocates besides the motion (its own arrays); with
   * KX_EXPORT_WORK_FIXED, what admission reserves for it (a request's memory account) */
  uint32_t work_per_frame;
  /* 1: it writes the derived fields (foot_contacts, global_root_heading, smooth_root_pos);
   * convert computes them only for a file one such format is written for */
  int reads_derived;
  /* 1: it resamples to a rate of its own (tracker_fps) from the motion's frames, so convert
   * keeps a file's rate for it rather than first resampling to Kimodo's 30 Hz */
  int own_rate;
  /* 1: of a G1 motion it reads only the root and the hinge angles (kx_motion.hinge_angles
   * where there are some), not the hinge rotations' bits: convert lets a G1 CSV reader take
   * the file's angles (kx_import_options.g1_angles_as_read) when only such formats are due */
  int angles_only;
  /* 0: of a motion with kimodo_local it reads neither global_rot_mats nor posed_joints, so
   * convert lets the builder leave them unset when only such formats are due
   * (kx_import_options.frames_unused) */
  int reads_frames;
} kx_format_desc;

/* An upper bound of any exporter's buffers that do not grow with T: the file sink's 64 KiB,
 * the zip writer's 256 KiB deflate output and zlib's ~262 KiB state, BVH's 256 KiB text
 * buffer and ~200 KiB of per-joint frame work (8 frames of 128 joints in vector lanes),
 * per-joint tables. (GLB's per-skeleton parts are built once for the process.) */
#define KX_EXPORT_WORK_FIXED (UINT64_C(1) << 20)

/* NULL when the name is unknown. */
const kx_format_desc *kx_format_find(const char *name);
const kx_format_desc *kx_format_at(int i); /* NULL past the end */
int kx_format_count(void);

/* The formats to write for input skeleton `skel`: the n named ones (given), or the
 * skeleton's defaults (!given); always in table order whatever order the names come in.
 * unsupported_format names the format and the skeleton. The names must be distinct. */
int kx_formats_resolve(kx_skel_id skel, int given, const char *const *names, int n,
                       const kx_format_desc **out, int *n_out, kx_error *err);

/* Exporters: one file each under daemon/export/ */
int kx_export_npz(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err);
int kx_export_bvh(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err);
int kx_export_qpos_csv(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err);
int kx_export_amass(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err);
int kx_export_glb(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err);
int kx_export_fbx(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err);
int kx_export_tracker(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err);

#endif
