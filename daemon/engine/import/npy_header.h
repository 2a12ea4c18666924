/* The header of one .npy member of an .npz (npz_read.c): versions 1.0, 2.0 and 3.0. */
#ifndef KX_IMPORT_NPY_HEADER_H
#define KX_IMPORT_NPY_HEADER_H

#include <stddef.h>
#include <stdint.h>

#include "common/kx_error.h"
#include "import/npz_read.h"

/* Parses the .npy at p[0..n) of the member named `member`; on success fills a (except
 * data) and *data_off (where the data starts). Errors are bad_request naming the member. */
int kx_npy_header_parse(const uint8_t *p, size_t n, const char *member, kx_npz_array *a,
                        size_t *data_off, kx_error *err);

#endif
