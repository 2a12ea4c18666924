/* G1 MuJoCo qpos CSV: constants of the exporter kx_export_qpos_csv (formats.h). Values are
 * printed with kx_fmt_sig(v, 9, ...) (numfmt.h). */
#ifndef KX_QPOS_CSV_H
#define KX_QPOS_CSV_H

#define KX_QPOS_COLUMNS 36 /* root xyz, root quaternion w x y z, 29 hinge angles */

#endif
