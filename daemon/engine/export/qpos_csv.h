/* G1 MuJoCo qpos CSV: what the exporter kx_export_qpos_csv (formats.h) and the CSV reader
 * share. Values are printed with kx_fmt_sig(v, 9, ...) (numfmt.h). */
#ifndef KX_QPOS_CSV_H
#define KX_QPOS_CSV_H

#include "motion/g1_hinge.h"
#include "motion/motion.h"
#include "export/options.h"

#define KX_QPOS_COLUMNS 36 /* root xyz, root quaternion w x y z, 29 hinge angles */

/* The hinge-angle rule an option set's g1_projection names (writing a CSV, and reading one
 * back). */
kx_g1_rule kx_qpos_csv_rule(const kx_option_set *o);

/* Frame t's 36 values (double, before the float32 rounding the file prints): root
 * position, root quaternion w x y z, hinge angles under rule. The tracker NPZ starts from
 * them too. */
void kx_qpos_row(const kx_motion *m, int t, const kx_g1_frames *g1, kx_g1_rule rule,
                 double row[KX_QPOS_COLUMNS]);

#endif
