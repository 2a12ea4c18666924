/* numpy .npz reader. The zip is walked through its central directory (as Python's zipfile
 * does), every offset and length is checked against the buffer before use, and each member
 * is an .npy whose header dict is parsed by a small literal parser (no eval). The input is
 * untrusted: any byte string must give an array set or an error, never a read outside buf. */
#include <errno.h>
#include <fcntl.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <libdeflate.h>
#include <zlib.h>

#include "import/npy_header.h"
#include "import/input_budget.h"
#include "import/npy_native.h"
#include "import/npz_read.h"

#define SIG_LOCAL 0x04034b50u
#define SIG_CENTRAL 0x02014b50u
#define SIG_ZIP64_END 0x06064b50u
#define SIG_ZIP64_LOCATOR 0x07064b50u
#define SIG_END 0x06054b50u
#define LIMIT32 0xFFFFFFFFu
#define LIMIT16 0xFFFFu
/* deflate cannot expand more than ~1032:1; a larger claimed size is a lie (or a bomb) */
#define MAX_INFLATE_RATIO 1032u
/* The sum of the members' declared uncompressed sizes. With the ratio above and members
 * that may not overlap, the sum is already at most ~1032 x the file size, but for a 1 GB
 * file that is a terabyte to allocate and inflate. Nothing this reader serves comes near
 * 16 GiB: the daemon takes at most its --max-payload (1 GiB by default) per request. */
#define MAX_TOTAL_USIZE (UINT64_C(16) << 30)

static uint16_t rd16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }

static uint32_t rd32(const uint8_t *p) {
  return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static uint64_t rd64(const uint8_t *p) { return (uint64_t)rd32(p) | ((uint64_t)rd32(p + 4) << 32); }

static int bad(kx_error *err, const char *fmt, const char *a) {
  return kx_fail(err, KX_E_BAD_REQUEST, fmt, a);
}

/* ---- zip ------------------------------------------------------------- */

typedef struct zip_dir {
  uint64_t n, cd_off, cd_size;
  size_t cd_end_limit; /* the central directory must end before this offset */
} zip_dir;

static int find_dir(const uint8_t *buf, size_t len, zip_dir *d, kx_error *err) {
  if (len < 22)
    return kx_fail(err, KX_E_BAD_REQUEST, "npz: too short for a zip archive");
  /* the end record is the last 22 bytes plus a comment of up to 65535 bytes; take the one
   * whose comment length reaches exactly the end of the buffer */
  size_t eocd = SIZE_MAX;
  size_t lowest = len - 22 > LIMIT16 ? len - 22 - LIMIT16 : 0;
  for (size_t i = len - 22 + 1; i-- > lowest;) {
    if (rd32(buf + i) == SIG_END && i + 22 + rd16(buf + i + 20) == len) {
      eocd = i;
      break;
    }
  }
  if (eocd == SIZE_MAX)
    return kx_fail(err, KX_E_BAD_REQUEST, "npz: no zip end of central directory record");
  const uint8_t *e = buf + eocd;
  d->n = rd16(e + 10);
  d->cd_size = rd32(e + 12);
  d->cd_off = rd32(e + 16);
  d->cd_end_limit = eocd;
  int multi_disk = rd16(e + 4) != 0 || rd16(e + 6) != 0;
  if (eocd >= 20 && rd32(buf + eocd - 20) == SIG_ZIP64_LOCATOR) {
    const uint8_t *l = buf + eocd - 20;
    uint64_t z64 = rd64(l + 8);
    if (rd32(l + 4) != 0 || rd32(l + 16) > 1)
      return kx_fail(err, KX_E_BAD_REQUEST, "npz: multi-disk zip archives are not supported");
    if (z64 > eocd - 20 || eocd - 20 - z64 < 56 || rd32(buf + z64) != SIG_ZIP64_END)
      return kx_fail(err, KX_E_BAD_REQUEST, "npz: bad zip64 end of central directory");
    const uint8_t *z = buf + z64;
    if (rd32(z + 16) != 0 || rd32(z + 20) != 0)
      return kx_fail(err, KX_E_BAD_REQUEST, "npz: multi-disk zip archives are not supported");
    d->n = rd64(z + 32);
    d->cd_size = rd64(z + 40);
    d->cd_off = rd64(z + 48);
    d->cd_end_limit = (size_t)z64;
  } else if (multi_disk) {
    return kx_fail(err, KX_E_BAD_REQUEST, "npz: multi-disk zip archives are not supported");
  }
  if (d->cd_off > d->cd_end_limit || d->cd_size > d->cd_end_limit - d->cd_off)
    return kx_fail(err, KX_E_BAD_REQUEST, "npz: central directory outside the file");
  if (d->n > d->cd_size / 46)
    return kx_fail(err, KX_E_BAD_REQUEST, "npz: central directory too small for %llu entries",
                   (unsigned long long)d->n);
  return 0;
}

typedef struct zip_member {
  char name[KX_NAME_MAX + 8];
  uint16_t flags, method;
  uint32_t crc;
  uint64_t csize, usize, offset;
  size_t data; /* first byte after the local header (set by locate_data) */
} zip_member;

/* Reads central entry at *pos (inside [.., end)), advancing *pos. */
static int read_central(const uint8_t *buf, size_t *pos, size_t end, zip_member *m, kx_error *err) {
  size_t p = *pos;
  if (end - p < 46 || rd32(buf + p) != SIG_CENTRAL)
    return kx_fail(err, KX_E_BAD_REQUEST, "npz: bad central directory entry");
  const uint8_t *c = buf + p;
  m->flags = rd16(c + 8);
  m->method = rd16(c + 10);
  m->crc = rd32(c + 16);
  m->csize = rd32(c + 20);
  m->usize = rd32(c + 24);
  size_t nl = rd16(c + 28), el = rd16(c + 30), cl = rd16(c + 32);
  m->offset = rd32(c + 42);
  if (end - p - 46 < nl + el + cl)
    return kx_fail(err, KX_E_BAD_REQUEST, "npz: central directory entry overruns");
  const uint8_t *name = c + 46;
  if (nl == 0 || nl >= sizeof m->name || memchr(name, 0, nl) != NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "npz: bad member name (length %zu)", nl);
  memcpy(m->name, name, nl);
  m->name[nl] = '\0';

  /* zip64 extra: the fields whose 32-bit slots are saturated, in this order */
  const uint8_t *x = name + nl, *xe = x + el;
  while (xe - x >= 4) {
    uint16_t tag = rd16(x), sz = rd16(x + 2);
    if ((size_t)(xe - x - 4) < sz)
      return bad(err, "npz member '%s': extra field overruns", m->name);
    if (tag == 0x0001) {
      const uint8_t *f = x + 4, *fe = f + sz;
      uint64_t *slots[3] = {&m->usize, &m->csize, &m->offset};
      for (int k = 0; k < 3; k++) {
        if (*slots[k] != LIMIT32)
          continue;
        if (fe - f < 8)
          return bad(err, "npz member '%s': zip64 extra field too short", m->name);
        *slots[k] = rd64(f);
        f += 8;
      }
    }
    x += 4 + sz;
  }
  *pos = p + 46 + nl + el + cl;
  return 0;
}

/* Finds the member's data (m->data): checks the local header against the central entry. */
static int locate_data(const uint8_t *buf, size_t len, zip_member *m, kx_error *err) {
  if (m->offset > len || len - m->offset < 30 || rd32(buf + m->offset) != SIG_LOCAL)
    return bad(err, "npz member '%s': bad local header", m->name);
  const uint8_t *l = buf + m->offset;
  size_t nl = rd16(l + 26), el = rd16(l + 28);
  size_t name_len = strlen(m->name);
  if (len - m->offset - 30 < nl + el)
    return bad(err, "npz member '%s': local header overruns the file", m->name);
  if (nl != name_len || memcmp(l + 30, m->name, nl) != 0)
    return bad(err, "npz member '%s': local header names another file", m->name);
  size_t s = (size_t)m->offset + 30 + nl + el;
  if (m->csize > len - s)
    return bad(err, "npz member '%s': data runs past the end of the file", m->name);
  m->data = s;
  return 0;
}

static int inflate_member(const uint8_t *src, uint64_t csize, uint8_t *dst, uint64_t usize,
                          const char *name, kx_error *err) {
  z_stream zs;
  memset(&zs, 0, sizeof zs);
  if (inflateInit2(&zs, -15) != Z_OK)
    return kx_fail(err, KX_E_INTERNAL, "npz member '%s': inflateInit2 failed", name);
  const uInt step = 1u << 30;
  uint64_t in_left = csize, out_left = usize;
  zs.next_in = (Bytef *)(uintptr_t)src;
  zs.next_out = dst;
  int zr = Z_OK;
  for (;;) {
    if (zs.avail_in == 0 && in_left > 0) {
      zs.avail_in = in_left > step ? step : (uInt)in_left;
      in_left -= zs.avail_in;
    }
    if (zs.avail_out == 0 && out_left > 0) {
      zs.avail_out = out_left > step ? step : (uInt)out_left;
      out_left -= zs.avail_out;
    }
    uInt ai = zs.avail_in, ao = zs.avail_out;
    zr = inflate(&zs, Z_NO_FLUSH);
    if (zr == Z_STREAM_END || (zr != Z_OK && zr != Z_BUF_ERROR))
      break;
    if (zs.avail_in == ai && zs.avail_out == ao) /* no progress: input or output exhausted */
      break;
  }
  int ok = zr == Z_STREAM_END && zs.total_out == usize && zs.avail_out == 0 && out_left == 0;
  inflateEnd(&zs);
  if (!ok)
    return bad(err, "npz member '%s': deflate data is corrupt or sizes disagree", name);
  return 0;
}

/* What can be checked of a member before anything is read or inflated. */
static int check_member(const uint8_t *buf, size_t len, zip_member *m, kx_error *err) {
  if (m->flags & 0x0041)
    return bad(err, "npz member '%s': encrypted members are not supported", m->name);
  if (m->method != 0 && m->method != 8)
    return bad(err, "npz member '%s': unsupported compression method", m->name);
  if (m->method == 0 && m->csize != m->usize)
    return bad(err, "npz member '%s': stored sizes disagree", m->name);
  if (m->method == 8 && (m->usize / MAX_INFLATE_RATIO > m->csize + 1 || m->usize > SIZE_MAX - 1))
    return bad(err, "npz member '%s': implausible uncompressed size", m->name);
  return locate_data(buf, len, m, err);
}

/* Reads member m (already through check_member) into a: a->alloc is malloc'd, a->data
 * points into it. Alignment: numpy pads the .npy header so that the data starts at a
 * multiple of 64 bytes from the member's start (16 in older numpy), and malloc returns
 * blocks aligned for max_align_t, so data past the header of an inflated member is aligned
 * for every dtype as it stands; only a header padded otherwise (not written by numpy) is
 * moved down to the block's start. */
static int read_member(const uint8_t *buf, const zip_member *m, kx_npz_array *a, kx_error *err) {
  const uint8_t *src = buf + m->data;
  size_t off;
  if (m->method == 0) {
    if (libdeflate_crc32(0, src, (size_t)m->usize) != m->crc)
      return bad(err, "npz member '%s': CRC mismatch", m->name);
    if (kx_npy_header_parse(src, (size_t)m->usize, m->name, a, &off, err) < 0)
      return -1;
    a->alloc = a->data = malloc(a->nbytes ? a->nbytes : 1);
    if (a->data == NULL)
      return kx_fail(err, KX_E_INTERNAL, "npz member '%s': out of memory", m->name);
    memcpy(a->data, src + off, a->nbytes);
    return 0;
  }
  uint8_t *out = malloc(m->usize ? (size_t)m->usize : 1), *out_data = out;
  if (out == NULL)
    return kx_fail(err, KX_E_INTERNAL, "npz member '%s': out of memory", m->name);
  if (inflate_member(src, m->csize, out, m->usize, m->name, err) < 0)
    goto fail;
  if (libdeflate_crc32(0, out, (size_t)m->usize) != m->crc) {
    bad(err, "npz member '%s': CRC mismatch", m->name);
    goto fail;
  }
  if (kx_npy_header_parse(out, (size_t)m->usize, m->name, a, &off, err) < 0)
    goto fail;
  if (off % _Alignof(max_align_t) != 0)
    memmove(out, out + off, a->nbytes);
  else
    out_data = out + off;
  a->alloc = out;
  a->data = out_data;
  return 0;
fail:
  free(out);
  return -1;
}

static int cmp_names(const void *x, const void *y) {
  const zip_member *a = *(const zip_member *const *)x;
  const zip_member *b = *(const zip_member *const *)y;
  return strcmp(a->name, b->name);
}

static int cmp_offsets(const void *x, const void *y) {
  const zip_member *a = *(const zip_member *const *)x;
  const zip_member *b = *(const zip_member *const *)y;
  return (a->offset > b->offset) - (a->offset < b->offset);
}

/* The directory as a whole, before any member is read: no name twice, no two members
 * sharing bytes (overlapping members let a small file unpack one deflate stream many
 * times), and a bounded total to inflate. v is scratch space for n pointers. */
/* limit: what the members may declare uncompressed in all (MAX_TOTAL_USIZE, or what is left
 * of a caller's cap); *total gets their sum. */
static int check_directory(zip_member *m, size_t n, const zip_member **v, uint64_t limit,
                           uint64_t *total_out, kx_error *err) {
  for (size_t i = 0; i < n; i++) v[i] = &m[i];
  qsort(v, n, sizeof *v, cmp_names);
  for (size_t i = 1; i < n; i++)
    if (strcmp(v[i - 1]->name, v[i]->name) == 0)
      return bad(err, "npz: member '%s' appears twice", v[i]->name);
  qsort(v, n, sizeof *v, cmp_offsets);
  uint64_t total = 0;
  for (size_t i = 0; i < n; i++) {
    /* [local header, end of data); a data descriptor, if any, follows and is not counted */
    uint64_t end = (uint64_t)v[i]->data + v[i]->csize;
    if (i + 1 < n && end > v[i + 1]->offset)
      return kx_fail(err, KX_E_BAD_REQUEST, "npz members '%s' and '%s': their bytes overlap",
                     v[i]->name, v[i + 1]->name);
    if (__builtin_add_overflow(total, v[i]->usize, &total))
      total = UINT64_MAX;
  }
  *total_out = total;
  if (total > MAX_TOTAL_USIZE)
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "npz: the members declare more than %llu GiB uncompressed",
                   (unsigned long long)(MAX_TOTAL_USIZE >> 30));
  if (total > limit)
    return kx_fail(err, KX_E_TOO_LARGE,
                   "npz: the members declare %llu bytes uncompressed, over the %llu bytes left "
                   "of the input limit",
                   (unsigned long long)total, (unsigned long long)limit);
  return 0;
}

static int read_mem(const uint8_t *buf, size_t len, uint64_t *budget, kx_npz *out, kx_error *err) {
  uint64_t taken = 0; /* of *budget, given back on failure */
  memset(out, 0, sizeof *out);
  zip_dir d = {0};
  if (buf == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "npz: no data");
  if (find_dir(buf, len, &d, err) < 0)
    return -1;
  if (d.n > (uint64_t)INT32_MAX)
    return kx_fail(err, KX_E_BAD_REQUEST, "npz: too many members");
  /* d.n <= cd_size / 46 (find_dir), so these are bounded by the file's size */
  size_t n = (size_t)d.n;
  zip_member *m = calloc(n ? n : 1, sizeof *m);
  const zip_member **v = calloc(n ? n : 1, sizeof *v);
  out->arrays = calloc(n ? n : 1, sizeof *out->arrays);
  if (m == NULL || v == NULL || out->arrays == NULL) {
    kx_fail(err, KX_E_INTERNAL, "npz: out of memory");
    goto fail;
  }
  size_t pos = (size_t)d.cd_off, end = (size_t)(d.cd_off + d.cd_size);
  for (size_t i = 0; i < n; i++) {
    if (read_central(buf, &pos, end, &m[i], err) < 0)
      goto fail;
    size_t nl = strlen(m[i].name);
    if (nl < 5 || memcmp(m[i].name + nl - 4, ".npy", 4) != 0 || nl - 4 >= KX_NAME_MAX) {
      bad(err, "npz member '%s': not a <name>.npy member", m[i].name);
      goto fail;
    }
    if (check_member(buf, len, &m[i], err) < 0)
      goto fail;
  }
  uint64_t total = 0;
  if (check_directory(m, n, v, budget ? kx_input_budget_left(budget) : UINT64_MAX, &total, err) < 0)
    goto fail;
  if (budget) { /* taken before anything is inflated: files read at once share the cap */
    if (!kx_input_budget_take(budget, total)) {
      kx_fail(err, KX_E_TOO_LARGE,
              "npz: the members declare %llu bytes, over the %llu left of the input limit",
              (unsigned long long)total, (unsigned long long)kx_input_budget_left(budget));
      goto fail;
    }
    taken = total;
  }
  for (size_t i = 0; i < n; i++) {
    kx_npz_array *a = &out->arrays[out->n];
    memset(a, 0, sizeof *a);
    if (read_member(buf, &m[i], a, err) < 0)
      goto fail;
    size_t nl = strlen(m[i].name) - 4;
    memcpy(a->name, m[i].name, nl);
    a->name[nl] = '\0';
    out->n++; /* owned by out from here */
    if (kx_npy_make_native(a, err) < 0)
      goto fail;
  }
  free(m);
  free(v);
  out->budgeted = taken;
  return 0;
fail:
  if (taken)
    kx_input_budget_give(budget, taken);
  free(m);
  free(v);
  kx_npz_free(out);
  return -1;
}

int kx_npz_read_mem(const uint8_t *buf, size_t len, kx_npz *out, kx_error *err) {
  return read_mem(buf, len, NULL, out, err);
}

/* Every message starts with the path, so a caller reading several files needs no wrapping. */
static int read_file(const char *path, uint64_t *budget, kx_npz *out, kx_error *err) {
  memset(out, 0, sizeof *out);
  char eb[128];
  int fd = open(path, O_RDONLY | O_CLOEXEC);
  if (fd < 0)
    return kx_fail(err, KX_E_IO_ERROR, "%s: open: %s", path, strerror_r(errno, eb, sizeof eb));
  struct stat st;
  if (fstat(fd, &st) < 0) {
    int e = errno;
    close(fd);
    return kx_fail(err, KX_E_IO_ERROR, "%s: stat: %s", path, strerror_r(e, eb, sizeof eb));
  }
  if (!S_ISREG(st.st_mode)) {
    close(fd);
    return kx_fail(err, KX_E_IO_ERROR, "%s: not a regular file", path);
  }
  /* A file within the cap is its members, a little deflate overhead and the zip's
   * records: a bigger one is refused before it is read into memory. */
  const uint64_t left = budget ? kx_input_budget_left(budget) : 0;
  if (budget && (uint64_t)st.st_size > left + left / 256 + (UINT64_C(1) << 20)) {
    close(fd);
    return kx_fail(err, KX_E_TOO_LARGE,
                   "%s: %llu bytes, over the %llu bytes left of the input "
                   "limit",
                   path, (unsigned long long)st.st_size, (unsigned long long)left);
  }
  size_t size = (size_t)st.st_size;
  uint8_t *buf = malloc(size ? size : 1);
  if (buf == NULL) {
    close(fd);
    return kx_fail(err, KX_E_INTERNAL, "%s: out of memory (%zu bytes)", path, size);
  }
  size_t got = 0;
  while (got < size) {
    ssize_t n = read(fd, buf + got, size - got);
    if (n < 0 && errno == EINTR)
      continue;
    if (n <= 0) {
      int e = n < 0 ? errno : 0;
      close(fd);
      free(buf);
      return kx_fail(err, KX_E_IO_ERROR, "%s: read: %s", path,
                     e ? strerror_r(e, eb, sizeof eb) : "file shrank while reading");
    }
    got += (size_t)n;
  }
  close(fd);
  kx_error merr;
  int rc = read_mem(buf, size, budget, out, &merr);
  free(buf);
  if (rc < 0)
    return kx_fail(err, merr.code, "%s: %s", path, merr.message);
  return 0;
}

int kx_npz_read_file(const char *path, kx_npz *out, kx_error *err) {
  return read_file(path, NULL, out, err);
}

int kx_npz_read_file_within(const char *path, uint64_t *budget, kx_npz *out, kx_error *err) {
  return read_file(path, budget, out, err);
}

int kx_npz_read_mem_within(const uint8_t *buf, size_t len, uint64_t *budget, kx_npz *out,
                           kx_error *err) {
  return read_mem(buf, len, budget, out, err);
}

const kx_npz_array *kx_npz_get(const kx_npz *z, const char *name) {
  for (int i = 0; i < z->n; i++)
    if (strcmp(z->arrays[i].name, name) == 0)
      return &z->arrays[i];
  return NULL;
}

void kx_npz_free(kx_npz *z) {
  if (z->arrays != NULL)
    for (int i = 0; i < z->n; i++) free(z->arrays[i].alloc);
  free(z->arrays);
  z->arrays = NULL;
  z->n = 0;
}
