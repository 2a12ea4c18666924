/* G1 MuJoCo qpos CSV: helpers of the exporter kx_export_qpos_csv (formats.h), exposed for
 * tests. */
#ifndef KX_QPOS_CSV_H
#define KX_QPOS_CSV_H

#include <stddef.h>

#define KX_QPOS_COLUMNS 36 /* root xyz, root quaternion w x y z, 29 hinge angles */
#define KX_QPOS_F32_MAX 32 /* room for one formatted value, NUL included */

/* v as text with at most 9 significant digits that strtof() reads back as exactly v
 * ("-0" keeps its sign; NaN/Inf as printf writes them). Writes a NUL, returns the length. */
size_t kx_qpos_fmt_f32(float v, char out[KX_QPOS_F32_MAX]);

#endif
