/* Number formatting for the text exporters, without printf in the hot loop.
 * Output is byte-identical to C's "%.<n>f" and Python's f"{v:.<n>f}" (exact decimal value of
 * the double, ties to even), so files match what a Python exporter writes. */
#ifndef KX_NUMFMT_H
#define KX_NUMFMT_H

#include <stddef.h>

/* Room that any kx_fmt_* call may need, NUL included (DBL_MAX in fixed notation). */
#define KX_FMT_MAX 352

/* v in fixed notation with `decimals` (0..9) digits after the point; a negative v (or -0.0)
 * keeps its '-' even when it rounds to zero ("-0.000000"), as printf does. v must be finite.
 * Writes a NUL and returns the length without it. */
size_t kx_fmt_fixed(double v, int decimals, char *out);

/* Python's repr(float): the shortest digits that read back as v, fixed notation for
 * exponents -4..15 ("0.03333333333333333", "30.0"), else "1e-05" / "1.5e+16".
 * v must be finite. Returns the length. */
size_t kx_fmt_repr(double v, char *out);

#endif
