/* Writes a numpy .npz (a zip of .npy members) to a kx_sink, one array at a time.
 * Shared by the Kimodo NPZ and AMASS exporters. */
#ifndef KX_NPZ_WRITER_H
#define KX_NPZ_WRITER_H

#include <stddef.h>
#include <stdint.h>

#include "common/kx_dtype.h"
#include "export/sink.h"
#include "export/zip.h"

typedef struct kx_npz_writer {
  kx_zip_writer zip; /* zip.force_zip64 may be set after kx_npz_begin (tests) */
  int compress;
  /* set after kx_npz_begin: the arrays given outlive the sink's flush (a motion's), so the
   * sink may write them from there in one go (kx_sink_write_ref) */
  int data_stable;
} kx_npz_writer; /* stack-allocatable */

int kx_npz_begin(kx_npz_writer *w, kx_sink *sink, int compress, kx_error *err);
/* descr: numpy dtype string, any of "<f4" "<f8" "<i8" "|b1" "|u1" "<U<n>" (e.g. "<U7", data is
 * UTF-32LE, n*4 bytes per item);
 * ndim 0 = 0-d array (shape ()), data nbytes must equal itemsize*prod(shape).
 * Member name is key + ".npy". Errors: internal for a bad descr/shape/size, io_error from
 * the sink. */
int kx_npz_add(kx_npz_writer *w, const char *key, const char *descr, int ndim,
               const uint64_t *shape, const void *data, size_t nbytes, kx_error *err);
int kx_npz_end(kx_npz_writer *w, kx_error *err); /* central directory + end records */
void kx_npz_release(kx_npz_writer *w);           /* frees internal buffers (also after an error) */

#endif
