/* Number formatting for the text exporters, without printf in the hot loop.
 * kx_fmt_fixed is byte-identical to C's "%.<n>f" and Python's f"{v:.<n>f}" (exact decimal
 * value of the double, ties to even), so files match what a Python exporter writes;
 * kx_fmt_sig rounds the same way to significant digits. */
#ifndef KX_NUMFMT_H
#define KX_NUMFMT_H

#include <stddef.h>

/* Room that any kx_fmt_* call may need, NUL included (DBL_MAX in fixed notation). */
#define KX_FMT_MAX 352

/* v in fixed notation with `decimals` (0..9) digits after the point; a negative v (or -0.0)
 * keeps its '-' even when it rounds to zero ("-0.000000"), as printf does. v must be finite.
 * Writes a NUL and returns the length without it; may scribble on the 2 bytes after the NUL
 * (within KX_FMT_MAX of out). */
size_t kx_fmt_fixed(double v, int decimals, char *out);

/* Room that kx_fmt_sig may need, NUL included. */
#define KX_FMT_SIG_MAX 32

/* v rounded to `digits` (1..17) significant digits, ties to even, with trailing zeros
 * dropped: the digits and notation of printf's "%.<digits>g" where that prints fixed
 * notation, and also fixed notation (not %g's exponent form) for 1e-7 <= |v| < 1e-4
 * ("0.0000123"). Below 1e-7, from 10^digits up, and for NaN/Inf it is "%.<digits>g"
 * ("1.5e-08", "1e+09"). -0.0 is "-0". With digits 9, strtof reads back any float32 v.
 * Writes a NUL and returns the length without it. */
size_t kx_fmt_sig(double v, int digits, char *out);

/* Python's repr(float): the shortest digits that read back as v, fixed notation for
 * exponents -4..15 ("0.03333333333333333", "30.0"), else "1e-05" / "1.5e+16".
 * v must be finite. Returns the length. */
size_t kx_fmt_repr(double v, char *out);

/* Python's repr(round(v, 6)): v rounded to 6 decimals (its exact value, ties to even, as
 * Python's round), then the shortest text of that double: "0.0", "-0.0", "5.63329",
 * "100.0", "1e-06", "1.2e-05". v must be finite. Writes a NUL and returns the length;
 * may scribble on the 6 bytes after it (within KX_FMT_MAX of out). */
size_t kx_fmt_round6(double v, char *out);

/* kx_fmt_round6((double)v, out), the same bytes (and scribbles), for a float32 v (every angle and position
 * of Kimodo's BVH): exact integer arithmetic on its 24-bit significand instead of the
 * double path's error terms. */
size_t kx_fmt_round6f(float v, char *out);

/* kx_fmt_round6f of v[0], v[1], v[2], each followed by a space (no NUL): a joint's angles in
 * one call. Returns the length; may scribble on the 6 bytes after it. */
size_t kx_fmt_round6f_3(const float *v, char *out);

/* Room past the end of kx_fmt_round6f_n's text that it may write on. */
#define KX_FMT_N_SLACK 64

/* kx_fmt_round6f of v[0] .. v[n-1], each followed by a space (no NUL): with AVX-512
 * (simd.h) 16 numbers at a time, the same bytes. Returns the length, or 0 when a value is
 * not finite (the text is then unusable); may write on the KX_FMT_N_SLACK bytes after it. */
size_t kx_fmt_round6f_n(const float *v, size_t n, char *out);

#endif
