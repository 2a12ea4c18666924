/* The npz reader on hand-made zips (local headers, central directory and end record
 * written byte by byte, and one by our writer): duplicate names refused and found before
 * any member is read, overlapping members refused, the total uncompressed size capped. */
#include <errno.h>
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

#include "import/npz_read.h"
#include "export/npz_writer.h"
#include "export/zip.h"
#include "testutil.h"


static void put32(uint8_t *p, uint32_t v) {
  for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}

/* Two members of one name, as our own writer makes them when asked. */
static void test_duplicate_members_refused(void **state) {
  (void)state;
  kx_npz_writer w;
  kx_mem_sink ms;
  kx_error err;
  kx_mem_sink_init(&ms);
  assert_int_equal(kx_npz_begin(&w, &ms.base, 0, &err), 0);
  float f = 1;
  assert_int_equal(kx_npz_add(&w, "a", "<f4", 0, NULL, &f, 4, &err), 0);
  assert_int_equal(kx_npz_add(&w, "b", "<f4", 0, NULL, &f, 4, &err), 0);
  assert_int_equal(kx_npz_add(&w, "a", "<f4", 0, NULL, &f, 4, &err), 0);
  assert_int_equal(kx_npz_end(&w, &err), 0);
  kx_npz_release(&w);
  kx_npz z;
  assert_int_equal(kx_npz_read_mem(ms.data, ms.len, &z, &err), -1);
  assert_non_null(strstr(err.message, "a.npy"));
  kx_mem_sink_release(&ms);
}

typedef struct hz {
  uint8_t *b;
  size_t len, cap;
} hz;

static void hz_put(hz *z, const void *p, size_t n) {
  if (z->len + n > z->cap) {
    z->cap = (z->len + n) * 2;
    z->b = realloc(z->b, z->cap);
    assert_non_null(z->b);
  }
  if (p != NULL)
    memcpy(z->b + z->len, p, n);
  else
    memset(z->b + z->len, 0, n);
  z->len += n;
}

static void hz_u16(hz *z, uint16_t v) {
  uint8_t b[2] = {(uint8_t)v, (uint8_t)(v >> 8)};
  hz_put(z, b, 2);
}

static void hz_u32(hz *z, uint32_t v) {
  uint8_t b[4];
  put32(b, v);
  hz_put(z, b, 4);
}

/* Local header + name; the member's bytes follow (hz_put). Returns the header's offset. */
static size_t hz_local(hz *z, const char *name, uint16_t method, uint32_t crc, uint32_t csize,
                       uint32_t usize) {
  size_t at = z->len;
  hz_u32(z, 0x04034b50u);
  hz_u16(z, 20);
  hz_u16(z, 0);
  hz_u16(z, method);
  hz_u32(z, 0); /* time, date */
  hz_u32(z, crc);
  hz_u32(z, csize);
  hz_u32(z, usize);
  hz_u16(z, (uint16_t)strlen(name));
  hz_u16(z, 0);
  hz_put(z, name, strlen(name));
  return at;
}

static void hz_central(hz *z, const char *name, uint16_t method, uint32_t crc, uint32_t csize,
                       uint32_t usize, uint32_t offset) {
  hz_u32(z, 0x02014b50u);
  hz_u16(z, 20);
  hz_u16(z, 20);
  hz_u16(z, 0);
  hz_u16(z, method);
  hz_u32(z, 0);
  hz_u32(z, crc);
  hz_u32(z, csize);
  hz_u32(z, usize);
  hz_u16(z, (uint16_t)strlen(name));
  hz_u16(z, 0); /* extra */
  hz_u16(z, 0); /* comment */
  hz_u16(z, 0); /* disk */
  hz_u16(z, 0); /* internal attributes */
  hz_u32(z, 0); /* external attributes */
  hz_u32(z, offset);
  hz_put(z, name, strlen(name));
}

static void hz_end(hz *z, uint16_t n, size_t cd_off) {
  size_t cd_size = z->len - cd_off;
  hz_u32(z, 0x06054b50u);
  hz_u32(z, 0); /* disks */
  hz_u16(z, n);
  hz_u16(z, n);
  hz_u32(z, (uint32_t)cd_size);
  hz_u32(z, (uint32_t)cd_off);
  hz_u16(z, 0);
}

/* A version 1.0 .npy of n bytes as '|u1' (header padded to 64 bytes, as numpy does) into
 * out, which holds at least 128 + n bytes. */
static size_t make_npy_u1(uint8_t *out, const uint8_t *data, size_t n) {
  char text[128];
  int tl =
      snprintf(text, sizeof text, "{'descr': '|u1', 'fortran_order': False, 'shape': (%zu,), }", n);
  size_t hl = 64 - 10;
  while (10 + hl < 10 + (size_t)tl + 1) hl += 64;
  memcpy(out, "\x93NUMPY\x01\x00", 8);
  out[8] = (uint8_t)hl;
  out[9] = (uint8_t)(hl >> 8);
  memset(out + 10, ' ', hl);
  memcpy(out + 10, text, (size_t)tl);
  out[10 + hl - 1] = '\n';
  memcpy(out + 10 + hl, data, n);
  return 10 + hl + n;
}

/* A name given twice is refused from the directory alone, before any member is read: here
 * the first copy is also corrupt, and the duplicate, not its CRC, is what is reported. */
static void test_duplicates_found_before_reading(void **state) {
  (void)state;
  kx_npz_writer w;
  kx_mem_sink ms;
  kx_error err;
  kx_mem_sink_init(&ms);
  assert_int_equal(kx_npz_begin(&w, &ms.base, 0, &err), 0);
  float f[4] = {1, 2, 3, 4};
  uint64_t s4[1] = {4};
  assert_int_equal(kx_npz_add(&w, "a", "<f4", 1, s4, f, sizeof f, &err), 0);
  assert_int_equal(kx_npz_add(&w, "b", "<f4", 1, s4, f, sizeof f, &err), 0);
  assert_int_equal(kx_npz_add(&w, "a", "<f4", 1, s4, f, sizeof f, &err), 0);
  assert_int_equal(kx_npz_end(&w, &err), 0);
  kx_npz_release(&w);
  /* the last data byte of the first member sits just before the second local header */
  size_t second = 0;
  for (size_t i = 4; i + 4 <= ms.len && second == 0; i++)
    if (memcmp(ms.data + i, "PK\3\4", 4) == 0)
      second = i;
  assert_true(second > 0);
  ms.data[second - 1] ^= 0x40;
  kx_npz z;
  assert_int_equal(kx_npz_read_mem(ms.data, ms.len, &z, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  if (strstr(err.message, "a.npy' appears twice") == NULL)
    fail_msg("expected the duplicate to be reported, got: %s", err.message);
  kx_mem_sink_release(&ms);
}

/* Member b's local header and data lie inside member a's data: each member is a valid .npy
 * with a good CRC, but the bytes are shared, which zip bombs use. The same two members one
 * after the other are read. */
static void test_overlapping_members_refused(void **state) {
  (void)state;
  static const uint8_t bdata[4] = {1, 2, 3, 4};
  uint8_t npy_b[256], inner[512], npy_a[1024];
  size_t nb = make_npy_u1(npy_b, bdata, sizeof bdata);
  uint32_t crc_b = (uint32_t)crc32_z(0, npy_b, nb);
  /* inner = b's local header, name and .npy: the data of array a */
  hz t = {0};
  hz_local(&t, "b.npy", 0, crc_b, (uint32_t)nb, (uint32_t)nb);
  hz_put(&t, npy_b, nb);
  assert_true(t.len <= sizeof inner);
  size_t ni = t.len;
  memcpy(inner, t.b, ni);
  free(t.b);
  size_t na = make_npy_u1(npy_a, inner, ni);
  uint32_t crc_a = (uint32_t)crc32_z(0, npy_a, na);

  for (int overlap = 0; overlap < 2; overlap++) {
    hz z = {0};
    size_t off_a = hz_local(&z, "a.npy", 0, crc_a, (uint32_t)na, (uint32_t)na);
    size_t data_a = z.len;
    hz_put(&z, npy_a, na);
    size_t off_b;
    if (overlap) {
      off_b = data_a + (na - ni); /* inside a: where a's array bytes start */
    } else {
      off_b = z.len;
      hz_put(&z, inner, ni);
    }
    size_t cd = z.len;
    hz_central(&z, "a.npy", 0, crc_a, (uint32_t)na, (uint32_t)na, (uint32_t)off_a);
    hz_central(&z, "b.npy", 0, crc_b, (uint32_t)nb, (uint32_t)nb, (uint32_t)off_b);
    hz_end(&z, 2, cd);
    kx_npz r;
    kx_error err;
    int rc = kx_npz_read_mem(z.b, z.len, &r, &err);
    if (!overlap) {
      if (rc != 0)
        fail_msg("the same members without overlap: %s", err.message);
      assert_int_equal(r.n, 2);
      const kx_npz_array *b = kx_npz_get(&r, "b");
      assert_non_null(b);
      assert_memory_equal(b->data, bdata, sizeof bdata);
      assert_int_equal(kx_npz_get(&r, "a")->nbytes, ni);
      kx_npz_free(&r);
    } else {
      assert_int_equal(rc, -1);
      assert_int_equal(err.code, KX_E_BAD_REQUEST);
      assert_non_null(strstr(err.message, "overlap"));
      assert_non_null(strstr(err.message, "a.npy"));
      assert_non_null(strstr(err.message, "b.npy"));
    }
    free(z.b);
  }
}

/* Five deflated members, each claiming just under 4 GiB, with as many compressed bytes as
 * the 1032:1 bound asks: each is plausible alone, together they pass the 16 GiB cap, and
 * the file is refused before anything is allocated for them. */
static void test_total_uncompressed_size_capped(void **state) {
  (void)state;
  const uint32_t usize = 0xFFFFFFF0u, csize = usize / 1032 + 1;
  hz z = {0};
  size_t offs[5];
  char names[5][16];
  for (int i = 0; i < 5; i++) {
    snprintf(names[i], sizeof names[i], "m%d.npy", i);
    offs[i] = hz_local(&z, names[i], 8, 0, csize, usize);
    hz_put(&z, NULL, csize); /* never inflated */
  }
  size_t cd = z.len;
  for (int i = 0; i < 5; i++) hz_central(&z, names[i], 8, 0, csize, usize, (uint32_t)offs[i]);
  hz_end(&z, 5, cd);
  kx_npz r;
  kx_error err;
  assert_int_equal(kx_npz_read_mem(z.b, z.len, &r, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  if (strstr(err.message, "16 GiB") == NULL)
    fail_msg("expected the total cap, got: %s", err.message);
  free(z.b);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_duplicate_members_refused),
      cmocka_unit_test(test_duplicates_found_before_reading),
      cmocka_unit_test(test_overlapping_members_refused),
      cmocka_unit_test(test_total_uncompressed_size_capped),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
