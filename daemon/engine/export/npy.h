/* numpy .npy headers, byte for byte as numpy 1.24's np.lib.format writes them. */
#ifndef KX_NPY_H
#define KX_NPY_H

#include <stddef.h>
#include <stdint.h>

/* numpy pads the header so the array data starts at a multiple of this. */
#define KX_NPY_ALIGN 64

/* Item size of a supported descr ("<f4" "<f8" "<i8" "|b1" "|u1" "<U<n>"), 0 when unsupported. */
size_t kx_npy_itemsize(const char *descr);

/* Writes the complete header (magic, version, length, dict, padding, '\n') into out.
 * Version 1.0 only: returns 0 when the header would not fit its u16 length (numpy would
 * write version 2.0; that takes thousands of dimensions), when cap is too small, or when
 * descr is unsupported.
 * KX_NPY_HEADER_MAX is enough for any ndim <= 8. */
#define KX_NPY_HEADER_MAX 512
size_t kx_npy_header(uint8_t *out, size_t cap, const char *descr, int ndim, const uint64_t *shape);

#endif
