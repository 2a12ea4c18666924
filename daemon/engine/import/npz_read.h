/* Reads numpy .npz files (stored or deflated members, npy format 1.0/2.0/3.0 headers,
 * zip64 records). Used by the CLI to push Kimodo outputs, and by tests. */
#ifndef KX_NPZ_READ_H
#define KX_NPZ_READ_H

#include <stddef.h>
#include <stdint.h>

#include "common/kx_dtype.h"
#include "common/kx_error.h"

typedef struct kx_npz_array {
  char name[KX_NAME_MAX]; /* member name without ".npy" */
  char descr[16];         /* numpy dtype string as in the header: "<f4", "|b1", "<U7", ... */
  size_t itemsize;
  int ndim;
  uint64_t shape[KX_MAX_DIMS];
  int fortran_order; /* 0: Fortran-order members are reordered (npy_native.h) */
  void *data;        /* little-endian bytes (big-endian members are swapped), C order,
                        inside alloc; aligned for the dtype (read_member in npz_read.c) */
  size_t nbytes;
  void *alloc; /* the block data lies in (freed by kx_npz_free; not for callers) */
} kx_npz_array;

typedef struct kx_npz {
  int n;
  kx_npz_array *arrays;
  uint64_t budgeted; /* what the _within readers took of their cap for it */
} kx_npz;

/* Errors: io_error (cannot read the file), bad_request (not a valid npz/npy; the message
 * names the member and what is wrong). kx_npz_read_file's messages start with "PATH: ". CRCs are checked; a name given twice, members
 * sharing bytes and more than 16 GiB declared uncompressed are refused before any member is
 * read. */
int kx_npz_read_file(const char *path, kx_npz *out, kx_error *err);
/* As kx_npz_read_file, within a cap shared by every file a command reads: refused
 * (too_large) before any member is inflated when the file is larger than *budget allows or
 * its zip directory declares more uncompressed bytes than *budget; on success *budget
 * drops by what the members declared. */
int kx_npz_read_file_within(const char *path, uint64_t *budget, kx_npz *out, kx_error *err);
/* The same for an archive already in memory. */
int kx_npz_read_mem_within(const uint8_t *buf, size_t len, uint64_t *budget, kx_npz *out,
                           kx_error *err);
int kx_npz_read_mem(const uint8_t *buf, size_t len, kx_npz *out, kx_error *err);
const kx_npz_array *kx_npz_get(const kx_npz *z, const char *name);
void kx_npz_free(kx_npz *z);

#endif
