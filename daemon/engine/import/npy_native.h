/* An .npy member's data as the readers use it: little-endian and C order. numpy writes
 * other layouts (Kimodo's converter stores Fortran-order arrays; a big-endian machine or
 * an explicit '>' dtype swaps the bytes), and numpy reads them all, so we do too. */
#ifndef KX_IMPORT_NPY_NATIVE_H
#define KX_IMPORT_NPY_NATIVE_H

#include "common/kx_error.h"
#include "import/npz_read.h"

/* Swaps a big-endian member's bytes (its descr then starts with '<') and reorders a
 * Fortran-order one into C order (fortran_order then 0), in a new block when needed.
 * Returns 0, or -1 with *err (out of memory) naming the member. */
int kx_npy_make_native(kx_npz_array *a, kx_error *err);

#endif
