/* The zip writer's layout, checked field by field by an independent parser here: signatures,
 * versions, flags, CRC = zlib crc32 of the member data, sizes, offsets, data descriptors,
 * zip64 extras and end records; deflated members inflate back; Python's zipfile reads the
 * archives (stored, deflated, forced zip64, 65535 members). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>
#include <zlib.h>

#include "export/zip.h"
#include "testutil.h"

#define PY KX_TEST_PY

static uint16_t rd16(const uint8_t *p) { return (uint16_t)(p[0] | p[1] << 8); }
static uint32_t rd32(const uint8_t *p) {
  return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}
static uint64_t rd64(const uint8_t *p) { return rd32(p) | (uint64_t)rd32(p + 4) << 32; }

static void fill(uint8_t *p, size_t n, uint32_t seed, int compressible) {
  for (size_t i = 0; i < n; i++) {
    seed = seed * 1103515245u + 12345u;
    p[i] = compressible ? (uint8_t)((i / 64) % 7 + (seed >> 30)) : (uint8_t)(seed >> 16);
  }
}

typedef struct member {
  const char *name;
  const uint8_t *data; /* whole member data (concatenated pieces) */
  size_t len;
  int compress;
} member;

static uint8_t *inflate_all(const uint8_t *src, size_t csize, size_t usize) {
  uint8_t *out = malloc(usize + 1);
  assert_non_null(out);
  z_stream zs;
  memset(&zs, 0, sizeof zs);
  assert_int_equal(inflateInit2(&zs, -15), Z_OK);
  zs.next_in = (Bytef *)(uintptr_t)src;
  zs.avail_in = (uInt)csize;
  zs.next_out = out;
  zs.avail_out = (uInt)usize + 1;
  assert_int_equal(inflate(&zs, Z_FINISH), Z_STREAM_END);
  assert_int_equal(zs.total_out, usize);
  assert_int_equal(zs.avail_in, 0); /* csize is exactly the deflate stream */
  inflateEnd(&zs);
  return out;
}

/* The end records of an archive of n members in buf[0..len), written from archive offset
 * base (see check_archive): the end of central directory, and the zip64 ones when needed.
 * Gives the central directory's offset (in archive offsets) and size. */
static void check_end(const uint8_t *buf, size_t len, uint64_t base, int n, int force64,
                      uint64_t *cd_off_out, uint64_t *cd_size_out) {
  /* end of central directory: no comment, so the last 22 bytes */
  assert_true(len >= 22);
  const uint8_t *e = buf + len - 22;
  assert_int_equal(rd32(e), 0x06054b50);
  assert_int_equal(rd16(e + 4), 0);
  assert_int_equal(rd16(e + 6), 0);
  assert_int_equal(rd16(e + 20), 0);
  uint64_t count = rd16(e + 10), cd_size = rd32(e + 12), cd_off = rd32(e + 16);
  assert_int_equal(rd16(e + 8), rd16(e + 10));
  int z64 = force64 || n >= 0xFFFF || base > 0;
  if (z64) {
    assert_true(len >= 22 + 20 + 56);
    const uint8_t *l = e - 20;
    assert_int_equal(rd32(l), 0x07064b50);
    assert_int_equal(rd32(l + 4), 0);
    assert_int_equal(rd32(l + 16), 1);
    uint64_t z64_off = rd64(l + 8);
    assert_int_equal(z64_off - base, (uint64_t)(len - 22 - 20 - 56));
    const uint8_t *z = buf + (z64_off - base);
    assert_int_equal(rd32(z), 0x06064b50);
    assert_int_equal(rd64(z + 4), 44);
    assert_int_equal(rd16(z + 14), 45);
    assert_int_equal(rd64(z + 24), rd64(z + 32));
    if (force64 || n >= 0xFFFF)
      assert_int_equal(count, 0xFFFF);
    if (force64)
      assert_int_equal(cd_size, 0xFFFFFFFFu);
    if (force64 || base > 0)
      assert_int_equal(cd_off, 0xFFFFFFFFu);
    count = rd64(z + 32);
    cd_size = rd64(z + 40);
    cd_off = rd64(z + 48);
    assert_int_equal(cd_off - base + cd_size, z64_off - base); /* directory, then zip64 end */
  } else {
    assert_int_equal(cd_off + cd_size, (uint64_t)(len - 22));
  }
  assert_int_equal(count, (uint64_t)n);
  *cd_off_out = cd_off;
  *cd_size_out = cd_size;
}

/* What a central directory entry says of its member (zip64 extra applied). */
typedef struct entry {
  uint16_t need, flags, method;
  uint32_t crc;
  uint64_t csize, usize, off;
  size_t nl, xl; /* name and extra lengths */
} entry;

/* The central directory entry at c, for member m. */
static void check_central(const uint8_t *c, const member *m, uint64_t base, int force64,
                          entry *en) {
  assert_int_equal(rd32(c), 0x02014b50);
  uint16_t made = rd16(c + 4), need = rd16(c + 6), flags = rd16(c + 8), method = rd16(c + 10);
  assert_int_equal(made >> 8, 3);         /* UNIX */
  assert_int_equal(rd16(c + 12), 0);      /* time 00:00 */
  assert_int_equal(rd16(c + 14), 0x0021); /* 1980-01-01 */
  uint32_t crc = rd32(c + 16);
  uint64_t csize = rd32(c + 20), usize = rd32(c + 24);
  size_t nl = rd16(c + 28), xl = rd16(c + 30);
  assert_int_equal(rd16(c + 32), 0);
  assert_int_equal(rd32(c + 38), 0600u << 16);
  uint64_t off = rd32(c + 42);
  assert_int_equal(nl, strlen(m->name));
  assert_memory_equal(c + 46, m->name, nl);
  assert_int_equal(method, m->compress ? 8 : 0);
  assert_int_equal(crc, (uint32_t)crc32_z(0, m->data, m->len));
  const uint8_t *x = c + 46 + nl;
  if (xl > 0) {
    assert_int_equal(rd16(x), 1);
    const uint8_t *f = x + 4;
    if (usize == 0xFFFFFFFFu) {
      usize = rd64(f);
      f += 8;
    }
    if (csize == 0xFFFFFFFFu) {
      csize = rd64(f);
      f += 8;
    }
    if (off == 0xFFFFFFFFu) {
      off = rd64(f);
      f += 8;
    }
    assert_int_equal(f - x, xl);
    assert_int_equal(need, 45);
  }
  if (force64) {
    assert_int_equal(xl, 28); /* all three fields */
    assert_int_equal(need, 45);
  } else if (base == 0 && m->len < 0xFFFFFFFFu) {
    assert_int_equal(xl, 0);
    assert_int_equal(need, 20);
  }
  assert_int_equal(usize, m->len);
  assert_int_equal(made & 0xFF, need);
  *en = (entry){.need = need,
                .flags = flags,
                .method = method,
                .crc = crc,
                .csize = csize,
                .usize = usize,
                .off = off,
                .nl = nl,
                .xl = xl};
}

/* The local header, data (inflated back when deflated) and data descriptor of member m, as
 * its central entry en describes it. Returns the bytes they take. */
static size_t check_local(const uint8_t *buf, uint64_t base, const member *m, const entry *en) {
  size_t nl = en->nl;
  uint64_t csize = en->csize, usize = en->usize;
  const uint8_t *l = buf + (en->off - base);
  assert_int_equal(rd32(l), 0x04034b50);
  assert_int_equal(rd16(l + 4), en->need);
  assert_int_equal(rd16(l + 6), en->flags);
  assert_int_equal(rd16(l + 8), en->method);
  assert_int_equal(rd16(l + 12), 0x0021);
  size_t lnl = rd16(l + 26), lxl = rd16(l + 28);
  assert_int_equal(lnl, nl);
  assert_memory_equal(l + 30, m->name, nl);
  int local64 = en->need == 45;
  if (local64) {
    assert_int_equal(lxl, 20);
    assert_int_equal(rd32(l + 18), 0xFFFFFFFFu);
    assert_int_equal(rd32(l + 22), 0xFFFFFFFFu);
    assert_int_equal(rd16(l + 30 + nl), 1);
    assert_int_equal(rd16(l + 32 + nl), 16);
  } else {
    assert_int_equal(lxl, 0);
  }
  const uint8_t *data = l + 30 + lnl + lxl;
  size_t consumed = 30 + lnl + lxl + (size_t)csize;
  if (m->compress) {
    assert_int_equal(en->flags & 0x0008, 0x0008); /* data descriptor */
    assert_int_equal(rd32(l + 14), 0);
    if (local64) {
      assert_int_equal(rd64(l + 30 + nl + 4), 0);
      assert_int_equal(rd64(l + 30 + nl + 12), 0);
    } else {
      assert_int_equal(rd32(l + 18), 0);
      assert_int_equal(rd32(l + 22), 0);
    }
    uint8_t *back = inflate_all(data, (size_t)csize, m->len);
    assert_memory_equal(back, m->data, m->len);
    free(back);
    const uint8_t *d = data + csize;
    assert_int_equal(rd32(d), 0x08074b50);
    assert_int_equal(rd32(d + 4), en->crc);
    if (local64) {
      assert_int_equal(rd64(d + 8), csize);
      assert_int_equal(rd64(d + 16), usize);
      consumed += 24;
    } else {
      assert_int_equal(rd32(d + 8), csize);
      assert_int_equal(rd32(d + 12), usize);
      consumed += 16;
    }
  } else {
    assert_int_equal(en->flags & 0x0008, 0);
    assert_int_equal(csize, usize);
    assert_int_equal(rd32(l + 14), en->crc);
    if (local64) {
      assert_int_equal(rd64(l + 30 + nl + 4), usize);
      assert_int_equal(rd64(l + 30 + nl + 12), csize);
    } else {
      assert_int_equal(rd32(l + 18), csize);
      assert_int_equal(rd32(l + 22), usize);
    }
    assert_memory_equal(data, m->data, m->len);
  }
  return consumed;
}

/* Checks an archive in buf[0..len) holding `ms`, written starting at archive offset `base`
 * (non-zero when the test pretends gigabytes came before). force64: zip64 everywhere. */
static void check_archive(const uint8_t *buf, size_t len, uint64_t base, const member *ms, int n,
                          int force64) {
  uint64_t cd_off, cd_size;
  check_end(buf, len, base, n, force64, &cd_off, &cd_size);
  size_t p = (size_t)(cd_off - base);
  uint64_t expect_local = base; /* members are contiguous from the start */
  for (int i = 0; i < n; i++) {
    entry en;
    check_central(buf + p, &ms[i], base, force64, &en);
    assert_int_equal(en.off, expect_local);
    expect_local += check_local(buf, base, &ms[i], &en);
    p += 46 + en.nl + en.xl;
  }
  assert_int_equal(expect_local, cd_off); /* the directory follows the last member */
  assert_int_equal(p, (size_t)(cd_off - base + cd_size));
}

/* Writes the members (each split into up to three pieces to exercise concatenation). */
static void write_archive(kx_mem_sink *ms, const member *m, int n, int force64, uint64_t base) {
  kx_zip_writer z;
  kx_error err;
  kx_mem_sink_init(ms);
  assert_int_equal(kx_zip_begin(&z, &ms->base, &err), 0);
  z.force_zip64 = force64;
  z.offset = base;
  for (int i = 0; i < n; i++) {
    size_t a = m[i].len / 3, b = m[i].len / 2;
    kx_zip_piece pieces[3] = {
        {m[i].data, a, 0}, {m[i].data + a, b - a, 0}, {m[i].data + b, m[i].len - b, 0}};
    if (kx_zip_add(&z, m[i].name, m[i].compress, pieces, 3, &err) != 0)
      fail_msg("%s", err.message);
  }
  assert_int_equal(kx_zip_end(&z, &err), 0);
  kx_zip_release(&z);
}


/* Python's zipfile must open the archive, find `n` members, pass testzip() (every CRC) and
 * give the member sizes from the central directory. */
static void python_check(const char *path, int n) {
  if (access(PY, X_OK) != 0)
    fail_msg("%s is required (scripts/setup.sh installs python3)", PY);
  char cmd[1024];
  snprintf(cmd, sizeof cmd,
           PY " -c \"import sys, zipfile, zlib\n"
              "z = zipfile.ZipFile(sys.argv[1])\n"
              "assert z.testzip() is None\n"
              "infos = z.infolist()\n"
              "assert len(infos) == int(sys.argv[2]), len(infos)\n"
              "for i in infos[:50]:\n"
              "    d = z.read(i)\n"
              "    assert len(d) == i.file_size and zlib.crc32(d) == i.CRC\n\" '%s' %d",
           path, n);
  assert_int_equal(system(cmd), 0);
}

static uint8_t *big_random, *big_text;
#define BIG (3u << 20) /* > one 1 MiB input chunk, many 256 KiB output chunks */

static void make_members(member *m) {
  if (big_random == NULL) {
    big_random = malloc(BIG);
    big_text = malloc(BIG);
    fill(big_random, BIG, 1, 0);
    fill(big_text, BIG, 2, 1);
  }
  static const uint8_t small[] = "hello, zip";
  m[0] = (member){"a.npy", small, sizeof small - 1, 0};
  m[1] = (member){"random.npy", big_random, BIG, 0};
  m[2] = (member){"empty.npy", small, 0, 0};
  m[3] = (member){"text_deflated.npy", big_text, BIG, 1};
  m[4] = (member){"random_deflated.npy", big_random, BIG, 1};
  m[5] = (member){"empty_deflated.npy", small, 0, 1};
  m[6] = (member){"small_deflated.npy", small, sizeof small - 1, 1};
}

static void test_layout_stored_and_deflated(void **state) {
  (void)state;
  member m[7];
  make_members(m);
  kx_mem_sink ms;
  write_archive(&ms, m, 7, 0, 0);
  check_archive(ms.data, ms.len, 0, m, 7, 0);
  char path[256];
  kx_test_save("plain.zip", ms.data, ms.len, path, sizeof path);
  python_check(path, 7);
  kx_mem_sink_release(&ms);
}

static void test_output_is_deterministic(void **state) {
  (void)state;
  member m[7];
  make_members(m);
  kx_mem_sink a, b;
  write_archive(&a, m, 7, 0, 0);
  write_archive(&b, m, 7, 0, 0);
  assert_int_equal(a.len, b.len);
  assert_memory_equal(a.data, b.data, a.len);
  kx_mem_sink_release(&a);
  kx_mem_sink_release(&b);
}

static void test_forced_zip64(void **state) {
  (void)state;
  member m[7];
  make_members(m);
  kx_mem_sink ms;
  write_archive(&ms, m, 7, 1, 0);
  check_archive(ms.data, ms.len, 0, m, 7, 1);
  char path[256];
  kx_test_save("forced64.zip", ms.data, ms.len, path, sizeof path);
  python_check(path, 7);
  kx_mem_sink_release(&ms);
}

/* Pretend 4 GiB were written before: local header offsets >= 0xFFFFFFFF need zip64 fields
 * in the central directory and the zip64 end records. */
static void test_large_offsets_use_zip64(void **state) {
  (void)state;
  member m[7];
  make_members(m);
  kx_mem_sink ms;
  uint64_t base = 0xFFFFFFF0u;
  write_archive(&ms, m, 7, 0, base);
  check_archive(ms.data, ms.len, base, m, 7, 0);
  /* the first member starts below the limit: no offset field; the next ones need it */
  kx_mem_sink_release(&ms);
}

static void test_many_members_use_zip64(void **state) {
  (void)state;
  enum { N = 0xFFFF };
  member *m = malloc(N * sizeof *m);
  char *names = malloc((size_t)N * 16);
  uint8_t *data = malloc(N);
  assert_non_null(m);
  assert_non_null(names);
  assert_non_null(data);
  for (int i = 0; i < N; i++) {
    snprintf(names + 16 * i, 16, "m%05d.npy", i);
    data[i] = (uint8_t)i;
    m[i] = (member){names + 16 * i, data + i, 1, i % 2};
  }
  kx_mem_sink ms;
  write_archive(&ms, m, N, 0, 0);
  check_archive(ms.data, ms.len, 0, m, N, 0);
  char path[256];
  kx_test_save("many.zip", ms.data, ms.len, path, sizeof path);
  python_check(path, N);
  kx_mem_sink_release(&ms);
  free(m);
  free(names);
  free(data);
}

static void test_utf8_name_flag(void **state) {
  (void)state;
  static const uint8_t d[] = {1, 2, 3};
  member m[2] = {{"caf\xc3\xa9.npy", d, 3, 0}, {"plain.npy", d, 3, 0}};
  kx_mem_sink ms;
  write_archive(&ms, m, 2, 0, 0);
  check_archive(ms.data, ms.len, 0, m, 2, 0);
  assert_int_equal(rd16(ms.data + 6) & 0x0800, 0x0800);
  size_t second = 30 + strlen(m[0].name) + 3;
  assert_int_equal(rd16(ms.data + second + 6) & 0x0800, 0);
  kx_mem_sink_release(&ms);
}

/* A failing sink: the error comes back and the writer refuses to continue. */
static int failing_write(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  (void)buf;
  if (s->bytes + len > 100)
    return kx_fail(err, KX_E_IO_ERROR, "write test.npz: No space left on device");
  s->bytes += len;
  return 0;
}

static void test_sink_error_propagates(void **state) {
  (void)state;
  kx_sink s = {.write = failing_write};
  kx_zip_writer z;
  kx_error err;
  uint8_t data[200];
  fill(data, sizeof data, 5, 0); /* incompressible: the deflated copy overflows the sink too */
  kx_zip_piece piece = {data, sizeof data, 0};
  assert_int_equal(kx_zip_begin(&z, &s, &err), 0);
  assert_int_equal(kx_zip_add(&z, "x.npy", 0, &piece, 1, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "test.npz"));
  assert_int_equal(kx_zip_add(&z, "y.npy", 0, &piece, 1, &err), -1);
  assert_int_equal(kx_zip_end(&z, &err), -1);
  kx_zip_release(&z);

  assert_int_equal(kx_zip_begin(&z, &s, &err), 0);
  s.bytes = 0;
  assert_int_equal(kx_zip_add(&z, "x.npy", 1, &piece, 1, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  kx_zip_release(&z);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_layout_stored_and_deflated),
      cmocka_unit_test(test_output_is_deterministic),
      cmocka_unit_test(test_forced_zip64),
      cmocka_unit_test(test_large_offsets_use_zip64),
      cmocka_unit_test(test_many_members_use_zip64),
      cmocka_unit_test(test_utf8_name_flag),
      cmocka_unit_test(test_sink_error_propagates),
  };
  int rc = cmocka_run_group_tests(tests, kx_test_tmpdir_setup, kx_test_tmpdir_teardown);
  free(big_random);
  free(big_text);
  return rc;
}
