/* Streaming zip writer (PKWARE APPNOTE 6.3): local header + data per member, then the
 * central directory, [zip64 end record + locator], end record. Never seeks, so it works on
 * any sink.
 *
 * Stored members: the CRC is computed over the pieces first, so the local header carries the
 * real CRC and sizes and the data is written from the caller's buffers without a copy. The
 * CRC is ISA-L's crc32_gzip_refl (zlib's polynomial and conditioning, chained the same way),
 * which folds 64 bytes a step with VPCLMULQDQ where the CPU has it.
 *
 * Deflated members use a data descriptor (general-purpose bit 3) instead of deflating into
 * memory first: memory stays one output chunk whatever the array size, and the data is read
 * once (CRC and deflate on the same chunk while it is in cache). Readers that matter take
 * sizes from the central directory (Python's zipfile, hence numpy; our npz_read), and
 * streaming readers can still find the end because deflate data is self-terminating. Whether
 * the member needs zip64 is decided up front from deflateBound(), an upper bound on the
 * compressed size.
 *
 * Timestamps are fixed at 1980-01-01 00:00 (DOS epoch) so output is deterministic; external
 * attributes are 0o600 << 16 as numpy's savez writes them. */
#include <stdlib.h>
#include <string.h>
#include <isa-l/crc.h>
#include <zlib.h>

#include "export/zip.h"

#define ZIP_LIMIT32 0xFFFFFFFFu
#define ZIP_LIMIT16 0xFFFFu
#define ZIP_CHUNK (1u << 20)       /* deflate input per call (avail_in is a 32-bit uInt) */
#define ZIP_OUT_CHUNK (256u << 10) /* deflate output buffer */

#define SIG_LOCAL 0x04034b50u
#define SIG_CENTRAL 0x02014b50u
#define SIG_DESCRIPTOR 0x08074b50u
#define SIG_ZIP64_END 0x06064b50u
#define SIG_ZIP64_LOCATOR 0x07064b50u
#define SIG_END 0x06054b50u

#define DOS_TIME 0x0000u
#define DOS_DATE 0x0021u            /* 1980-01-01: ((1980-1980) << 9) | (1 << 5) | 1 */
#define VERSION_MADE_BY (3u << 8)   /* host: UNIX, so external attrs are mode bits */
#define EXTERNAL_ATTR (0600u << 16) /* as Python's zipfile.writestr */
#define FLAG_DESCRIPTOR 0x0008u
#define FLAG_UTF8 0x0800u

/* Little-endian record builder over a small stack buffer. */
typedef struct rec {
  uint8_t b[128];
  size_t n;
} rec;

static void le16(rec *r, uint32_t v) {
  r->b[r->n++] = (uint8_t)v;
  r->b[r->n++] = (uint8_t)(v >> 8);
}

static void le32(rec *r, uint32_t v) {
  for (int i = 0; i < 4; i++) r->b[r->n++] = (uint8_t)(v >> (8 * i));
}

static void le64(rec *r, uint64_t v) {
  for (int i = 0; i < 8; i++) r->b[r->n++] = (uint8_t)(v >> (8 * i));
}

static uint32_t clamp32(uint64_t v, int big) { return big ? ZIP_LIMIT32 : (uint32_t)v; }

static int emit(kx_zip_writer *z, const void *p, size_t n, int stable, kx_error *err) {
  if (n == 0)
    return 0;
  if ((stable ? kx_sink_write_ref(z->sink, p, n, err) : kx_sink_write(z->sink, p, n, err)) < 0) {
    z->failed = 1;
    return -1;
  }
  z->offset += n;
  return 0;
}

int kx_zip_begin(kx_zip_writer *z, kx_sink *sink, kx_error *err) {
  (void)err;
  memset(z, 0, sizeof *z);
  z->sink = sink;
  z->level = Z_DEFAULT_COMPRESSION; /* 6, as zipfile's ZIP_DEFLATED */
  return 0;
}

void kx_zip_release(kx_zip_writer *z) {
  for (int i = 0; i < z->n; i++) free(z->entries[i].name);
  free(z->entries);
  free(z->out);
  z->entries = NULL;
  z->out = NULL;
  z->n = z->cap = 0;
}

static int name_is_ascii(const char *s) {
  for (; *s; s++)
    if ((unsigned char)*s >= 0x80)
      return 0;
  return 1;
}

static int write_local(kx_zip_writer *z, const kx_zip_entry *e, size_t name_len, kx_error *err) {
  rec r = {.n = 0};
  le32(&r, SIG_LOCAL);
  le16(&r, e->zip64 ? 45 : 20);
  le16(&r, e->flags);
  le16(&r, e->method);
  le16(&r, DOS_TIME);
  le16(&r, DOS_DATE);
  int desc = (e->flags & FLAG_DESCRIPTOR) != 0;
  /* with a data descriptor, CRC and sizes are zero here (APPNOTE 4.4.4) */
  le32(&r, desc ? 0 : e->crc);
  le32(&r, e->zip64 ? ZIP_LIMIT32 : desc ? 0 : (uint32_t)e->csize);
  le32(&r, e->zip64 ? ZIP_LIMIT32 : desc ? 0 : (uint32_t)e->usize);
  le16(&r, (uint32_t)name_len);
  le16(&r, e->zip64 ? 20 : 0);
  if (emit(z, r.b, r.n, 0, err) < 0 || emit(z, e->name, name_len, 0, err) < 0)
    return -1;
  if (e->zip64) {
    /* local zip64 extra: both sizes, always (APPNOTE 4.5.3) */
    rec x = {.n = 0};
    le16(&x, 0x0001);
    le16(&x, 16);
    le64(&x, desc ? 0 : e->usize);
    le64(&x, desc ? 0 : e->csize);
    if (emit(z, x.b, x.n, 0, err) < 0)
      return -1;
  }
  return 0;
}

static int write_stored(kx_zip_writer *z, kx_zip_entry *e, size_t name_len,
                        const kx_zip_piece *pieces, int n_pieces, kx_error *err) {
  uint32_t crc = 0;
  /* one call per piece; an empty piece is skipped, since its data may be NULL */
  for (int i = 0; i < n_pieces; i++)
    if (pieces[i].len > 0)
      crc = crc32_gzip_refl(crc, pieces[i].data, pieces[i].len);
  e->crc = (uint32_t)crc;
  e->csize = e->usize;
  if (write_local(z, e, name_len, err) < 0)
    return -1;
  for (int i = 0; i < n_pieces; i++)
    if (emit(z, pieces[i].data, pieces[i].len, pieces[i].stable, err) < 0)
      return -1;
  return 0;
}

static int deflate_out(kx_zip_writer *z, z_stream *zs, kx_zip_entry *e, kx_error *err) {
  size_t n = z->out_cap - zs->avail_out;
  if (emit(z, z->out, n, 0, err) < 0)
    return -1;
  e->csize += n;
  zs->next_out = z->out;
  zs->avail_out = (uInt)z->out_cap;
  return 0;
}

static int write_deflated(kx_zip_writer *z, kx_zip_entry *e, size_t name_len,
                          const kx_zip_piece *pieces, int n_pieces, kx_error *err) {
  if (z->out == NULL) {
    z->out = malloc(ZIP_OUT_CHUNK);
    if (z->out == NULL)
      return kx_fail(err, KX_E_INTERNAL, "zip %s: out of memory", e->name);
    z->out_cap = ZIP_OUT_CHUNK;
  }
  z_stream zs;
  memset(&zs, 0, sizeof zs);
  /* raw deflate (windowBits -15): zip carries its own header fields */
  if (deflateInit2(&zs, z->level, Z_DEFLATED, -15, 8, Z_DEFAULT_STRATEGY) != Z_OK)
    return kx_fail(err, KX_E_INTERNAL, "zip %s: deflateInit2 failed", e->name);
  int rc = -1;
  uint64_t bound = deflateBound(&zs, (uLong)e->usize);
  if (z->force_zip64 || e->usize >= ZIP_LIMIT32 || bound >= ZIP_LIMIT32)
    e->zip64 = 1;
  if (write_local(z, e, name_len, err) < 0)
    goto done;

  uint32_t crc = 0;
  zs.next_out = z->out;
  zs.avail_out = (uInt)z->out_cap;
  for (int i = 0; i < n_pieces; i++) {
    const uint8_t *p = pieces[i].data;
    for (size_t off = 0; off < pieces[i].len; off += ZIP_CHUNK) {
      size_t n = pieces[i].len - off < ZIP_CHUNK ? pieces[i].len - off : ZIP_CHUNK;
      crc = crc32_gzip_refl(crc, p + off, n);
      zs.next_in = (Bytef *)(uintptr_t)(p + off); /* zlib does not write through next_in */
      zs.avail_in = (uInt)n;
      while (zs.avail_in > 0) {
        if (deflate(&zs, Z_NO_FLUSH) == Z_STREAM_ERROR) {
          kx_fail(err, KX_E_INTERNAL, "zip %s: deflate failed", e->name);
          goto done;
        }
        if (zs.avail_out == 0 && deflate_out(z, &zs, e, err) < 0)
          goto done;
      }
    }
  }
  for (;;) {
    int zr = deflate(&zs, Z_FINISH);
    if (zr != Z_OK && zr != Z_STREAM_END) { /* output space is never 0 here */
      kx_fail(err, KX_E_INTERNAL, "zip %s: deflate failed (%d)", e->name, zr);
      goto done;
    }
    if ((zs.avail_out == 0 || zr == Z_STREAM_END) && deflate_out(z, &zs, e, err) < 0)
      goto done;
    if (zr == Z_STREAM_END)
      break;
  }
  e->crc = (uint32_t)crc;

  rec r = {.n = 0};
  le32(&r, SIG_DESCRIPTOR);
  le32(&r, e->crc);
  if (e->zip64) { /* sizes are 8 bytes when the local header has a zip64 extra */
    le64(&r, e->csize);
    le64(&r, e->usize);
  } else {
    le32(&r, (uint32_t)e->csize);
    le32(&r, (uint32_t)e->usize);
  }
  if (emit(z, r.b, r.n, 0, err) < 0)
    goto done;
  rc = 0;
done:
  deflateEnd(&zs);
  return rc;
}

int kx_zip_add(kx_zip_writer *z, const char *name, int compress, const kx_zip_piece *pieces,
               int n_pieces, kx_error *err) {
  if (z->failed)
    return kx_fail(err, KX_E_INTERNAL, "zip %s: archive already failed", name);
  size_t name_len = strlen(name);
  if (name_len == 0 || name_len > ZIP_LIMIT16)
    return kx_fail(err, KX_E_INTERNAL, "zip: bad member name length %zu", name_len);
  if (z->n == z->cap) {
    int cap = z->cap ? z->cap * 2 : 16;
    kx_zip_entry *p = realloc(z->entries, (size_t)cap * sizeof *p);
    if (p == NULL)
      return kx_fail(err, KX_E_INTERNAL, "zip %s: out of memory", name);
    z->entries = p;
    z->cap = cap;
  }
  kx_zip_entry *e = &z->entries[z->n];
  memset(e, 0, sizeof *e);
  e->name = malloc(name_len + 1);
  if (e->name == NULL)
    return kx_fail(err, KX_E_INTERNAL, "zip %s: out of memory", name);
  memcpy(e->name, name, name_len + 1);
  z->n++; /* owned by the writer from here, freed by kx_zip_release */

  e->offset = z->offset;
  e->method = compress ? 8 : 0;
  e->flags = (uint16_t)((compress ? FLAG_DESCRIPTOR : 0) | (name_is_ascii(name) ? 0 : FLAG_UTF8));
  for (int i = 0; i < n_pieces; i++) e->usize += pieces[i].len;
  if (!compress && (z->force_zip64 || e->usize >= ZIP_LIMIT32))
    e->zip64 = 1;
  if (z->offset >= ZIP_LIMIT32) /* the central record needs zip64; say so in both */
    e->zip64 = 1;
  int rc = compress ? write_deflated(z, e, name_len, pieces, n_pieces, err)
                    : write_stored(z, e, name_len, pieces, n_pieces, err);
  if (rc < 0)
    z->failed = 1;
  return rc;
}

static int write_central(kx_zip_writer *z, const kx_zip_entry *e, kx_error *err) {
  int force = z->force_zip64;
  int big_u = force || e->usize >= ZIP_LIMIT32;
  int big_c = force || e->csize >= ZIP_LIMIT32;
  int big_o = force || e->offset >= ZIP_LIMIT32;
  size_t name_len = strlen(e->name);
  /* central zip64 extra: only the fields whose 32-bit slot is 0xFFFFFFFF, in this order */
  rec x = {.n = 0};
  if (big_u || big_c || big_o) {
    le16(&x, 0x0001);
    le16(&x, (uint32_t)(8 * (big_u + big_c + big_o)));
    if (big_u)
      le64(&x, e->usize);
    if (big_c)
      le64(&x, e->csize);
    if (big_o)
      le64(&x, e->offset);
  }
  int v = (e->zip64 || x.n) ? 45 : 20;
  rec r = {.n = 0};
  le32(&r, SIG_CENTRAL);
  le16(&r, VERSION_MADE_BY | (uint32_t)v);
  le16(&r, (uint32_t)v);
  le16(&r, e->flags);
  le16(&r, e->method);
  le16(&r, DOS_TIME);
  le16(&r, DOS_DATE);
  le32(&r, e->crc);
  le32(&r, clamp32(e->csize, big_c));
  le32(&r, clamp32(e->usize, big_u));
  le16(&r, (uint32_t)name_len);
  le16(&r, (uint32_t)x.n);
  le16(&r, 0); /* comment */
  le16(&r, 0); /* disk number start */
  le16(&r, 0); /* internal attributes */
  le32(&r, EXTERNAL_ATTR);
  le32(&r, clamp32(e->offset, big_o));
  if (emit(z, r.b, r.n, 0, err) < 0 || emit(z, e->name, name_len, 0, err) < 0 ||
      emit(z, x.b, x.n, 0, err) < 0)
    return -1;
  return 0;
}

int kx_zip_end(kx_zip_writer *z, kx_error *err) {
  if (z->failed)
    return kx_fail(err, KX_E_INTERNAL, "zip: archive already failed");
  uint64_t cd_start = z->offset;
  for (int i = 0; i < z->n; i++)
    if (write_central(z, &z->entries[i], err) < 0)
      return -1;
  uint64_t cd_size = z->offset - cd_start;
  uint64_t count = (uint64_t)z->n;
  int big_n = z->force_zip64 || count >= ZIP_LIMIT16;
  int big_s = z->force_zip64 || cd_size >= ZIP_LIMIT32;
  int big_o = z->force_zip64 || cd_start >= ZIP_LIMIT32;
  if (big_n || big_s || big_o) {
    uint64_t z64_end = z->offset;
    rec r = {.n = 0};
    le32(&r, SIG_ZIP64_END);
    le64(&r, 44); /* size of the rest of this record */
    le16(&r, VERSION_MADE_BY | 45);
    le16(&r, 45);
    le32(&r, 0); /* this disk */
    le32(&r, 0); /* disk with the central directory */
    le64(&r, count);
    le64(&r, count);
    le64(&r, cd_size);
    le64(&r, cd_start);
    le32(&r, SIG_ZIP64_LOCATOR);
    le32(&r, 0); /* disk with the zip64 end record */
    le64(&r, z64_end);
    le32(&r, 1); /* total disks */
    if (emit(z, r.b, r.n, 0, err) < 0)
      return -1;
  }
  rec r = {.n = 0};
  le32(&r, SIG_END);
  le16(&r, 0);
  le16(&r, 0);
  le16(&r, big_n ? ZIP_LIMIT16 : (uint32_t)count);
  le16(&r, big_n ? ZIP_LIMIT16 : (uint32_t)count);
  le32(&r, clamp32(cd_size, big_s));
  le32(&r, clamp32(cd_start, big_o));
  le16(&r, 0); /* comment */
  return emit(z, r.b, r.n, 0, err);
}
