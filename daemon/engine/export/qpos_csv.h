/* G1 MuJoCo qpos CSV: what the exporter kx_export_qpos_csv (formats.h), its BONES-SEED
 * layout and the CSV readers share. Values are printed with kx_fmt_sig(v, 9, ...). */
#ifndef KX_QPOS_CSV_H
#define KX_QPOS_CSV_H

#include "common/kx_error.h"
#include "export/options.h"
#include "export/sink.h"
#include "motion/g1_hinge.h"
#include "motion/motion.h"

#define KX_QPOS_COLUMNS 36 /* root xyz, root quaternion w x y z, 29 hinge angles */

/* The hinge-angle rule an option set's g1_projection names (writing a CSV, and reading one
 * back). */
kx_g1_rule kx_qpos_csv_rule(const kx_option_set *o);

/* The hinge frames for a g1skel34 motion; NULL (unsupported_format) for another skeleton. */
const kx_g1_frames *kx_qpos_csv_prepare(const kx_motion *m, kx_error *err);
/* Frame t's 36 values (double, before the float32 rounding the file prints): root
 * position, root quaternion w x y z, hinge angles under rule. The tracker NPZ starts from
 * them too. */
void kx_qpos_row(const kx_motion *m, int t, const kx_g1_frames *g1, kx_g1_rule rule,
                 double row[KX_QPOS_COLUMNS]);

/* BONES-SEED layout (csv_layout "bones_seed"): Frame, the root position in centimetres, the
 * root orientation as extrinsic X-Y-Z Euler degrees, then "<MJCF joint>_dof" in degrees. */
#define KX_BONES_ROOT_COLUMNS 7
extern const char *const kx_bones_csv_root_columns[KX_BONES_ROOT_COLUMNS];
#define KX_BONES_DOF_SUFFIX "_dof"
/* Largest |value| read back: a degree value past a full turn, or a root over 10 km away,
 * is a file in other units. */
#define KX_BONES_MAX_DEGREES 360.0
#define KX_BONES_MAX_CM 1e6
int kx_export_bones_csv(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err);

#endif
