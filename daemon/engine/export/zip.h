/* A streaming zip writer over a kx_sink: no seeking, members written one after another,
 * central directory at the end. Stored members carry real sizes in their local header;
 * deflated members use a data descriptor (see zip.c). Zip64 records are written when a
 * size, an offset or the member count needs them (or always, with force_zip64). */
#ifndef KX_ZIP_H
#define KX_ZIP_H

#include <stddef.h>
#include <stdint.h>

#include "export/sink.h"

/* One contiguous piece of a member's data; a member is the concatenation of its pieces,
 * so an npy header and the array bytes go out without being copied together. */
typedef struct kx_zip_piece {
  const void *data;
  size_t len;
  int stable; /* data outlives the sink's flush (kx_sink_write_ref) */
} kx_zip_piece;

typedef struct kx_zip_entry {
  char *name;      /* malloc'd */
  uint16_t method; /* 0 stored, 8 deflate */
  uint16_t flags;  /* general-purpose bits */
  int zip64;       /* local header carried a zip64 extra field */
  uint32_t crc;
  uint64_t csize, usize, offset;
} kx_zip_entry;

typedef struct kx_zip_writer {
  kx_sink *sink;
  uint64_t offset; /* bytes written to the archive so far */
  int force_zip64; /* tests: write zip64 fields and records even for small archives */
  int level;       /* deflate level, default 6 (zlib's default, as numpy's ZIP_DEFLATED) */
  int failed;      /* a write failed: the archive is unusable */
  int n, cap;
  kx_zip_entry *entries;
  uint8_t *out; /* deflate output chunk */
  size_t out_cap;
} kx_zip_writer;

int kx_zip_begin(kx_zip_writer *z, kx_sink *sink, kx_error *err);
/* Adds one member. compress: deflate (method 8), else stored. */
int kx_zip_add(kx_zip_writer *z, const char *name, int compress, const kx_zip_piece *pieces,
               int n_pieces, kx_error *err);
/* Central directory, zip64 end records when needed, end of central directory. */
int kx_zip_end(kx_zip_writer *z, kx_error *err);
void kx_zip_release(kx_zip_writer *z);

#endif
