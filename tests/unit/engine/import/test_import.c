/* Importers on hostile input (import.h, npz_read.h): every refusal names the file, line or
 * member, and memory stays bounded: a BVH claiming 10^9 frames, a CSV with a line of
 * megabytes, an NPZ member whose deflate stream inflates far past its declared size (a
 * deflate bomb) or declares an implausible size. Peak memory is read from getrusage. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <math.h>
#include <string.h>
#include <sys/resource.h>

#include <cmocka.h>
#include <zlib.h>

#include "import/import.h"
#include "import/npz_read.h"
#include "testutil.h"

#define MB (1024L * 1024L)

static long peak_kb(void) {
  struct rusage u;
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss;
}

static char *slurp(const char *path, size_t *n) {
  FILE *f = fopen(path, "rb");
  if (!f)
    fail_msg("cannot open %s", path);
  fseek(f, 0, SEEK_END);
  long len = ftell(f);
  rewind(f);
  char *b = malloc((size_t)len + 1);
  assert_int_equal(fread(b, 1, (size_t)len, f), (size_t)len);
  fclose(f);
  b[len] = 0;
  *n = (size_t)len;
  return b;
}

static void expect(int rc, const kx_error *err, const char *needle) {
  assert_int_equal(rc, -1);
  if (!strstr(err->message, needle))
    fail_msg("want '%s' in: %s", needle, err->message);
}

/* The project's reference BVH of the first SOMA example. */
static char *reference_bvh(size_t *n) {
  char path[512];
  snprintf(path, sizeof path, "%s/reference/bvh/soma-01_single_text_prompt.bvh",
           kx_test_data_dir());
  return slurp(path, n);
}

static void test_bvh_frames_claim(void **state) {
  (void)state;
  size_t n;
  char *bvh = reference_bvh(&n);
  kx_imported im;
  kx_error err;
  kx_import_options o = {0};
  char *fr = strstr(bvh, "Frames: ");
  assert_non_null(fr);
  assert_int_equal(kx_import_bvh(bvh, n, &o, &im, &err), 0); /* the file itself reads */
  assert_int_equal(im.motions[0].T, atoi(fr + 8));
  kx_imported_free(&im);
  char *eol = strchr(fr, '\n');
  size_t head = (size_t)(fr - bvh);
  char *big = malloc(n + 32);
  int k = snprintf(big, n + 32, "%.*sFrames: 1000000000%s", (int)head, bvh, eol);
  long before = peak_kb();
  expect(kx_import_bvh(big, (size_t)k, &o, &im, &err), &err,
         "Frames: 1000000000, but the file holds at most");
  assert_non_null(strstr(err.message, "line "));
  if (peak_kb() - before > 64 * 1024)
    fail_msg("peak memory grew by %ld kB", peak_kb() - before);
  /* another hierarchy: named by its first joint that differs */
  char *spine = strstr(bvh, "JOINT Spine1");
  assert_non_null(spine);
  memcpy(spine, "JOINT Spine9", 12);
  expect(kx_import_bvh(bvh, n, &o, &im, &err), &err, "'Spine9'");
  free(big);
  free(bvh);
}

static const kx_extra_array *extra(const kx_motion *m, const char *name) {
  for (int i = 0; i < m->n_extras; i++)
    if (strcmp(m->extras[i].name, name) == 0)
      return &m->extras[i];
  return NULL;
}

/* A BVH's Z-Y-X angles are kept (float32 plus residual give the file's value back); a file
 * with another channel order gets none. */
static void test_bvh_kept_angles(void **state) {
  (void)state;
  size_t n;
  char *bvh = reference_bvh(&n);
  kx_imported im;
  kx_error err;
  kx_import_options o = {0};
  assert_int_equal(kx_import_bvh(bvh, n, &o, &im, &err), 0);
  const kx_motion *m = &im.motions[0];
  const kx_extra_array *hi = extra(m, "bvh_rotations"), *lo = extra(m, "bvh_rotations_residual");
  assert_non_null(hi);
  assert_non_null(lo);
  assert_int_equal(hi->dtype, KX_DT_F4);
  assert_int_equal(hi->ndim, 3);
  assert_true(hi->shape[0] == (uint64_t)m->T && hi->shape[1] == 77 && hi->shape[2] == 3);
  /* frame 0: Root's six values, Hips' position, then Hips' Z Y X (joint 0) */
  char *p = strstr(bvh, "Frame Time:");
  assert_non_null(p);
  p = strchr(p, '\n') + 1;
  double v[12];
  for (int i = 0; i < 12; i++) v[i] = strtod(p, &p);
  for (int c = 0; c < 3; c++) {
    const float h = ((const float *)hi->data)[c], l = ((const float *)lo->data)[c];
    char a[64], b[64];
    snprintf(a, sizeof a, "%.6f", (double)h + (double)l);
    snprintf(b, sizeof b, "%.6f", v[9 + c]);
    assert_string_equal(a, b);
    assert_true(fabs((double)h + (double)l - v[9 + c]) < 1e-9);
    assert_true(fabs((double)h - v[9 + c]) > 1e-7 || c != 1); /* float32 alone is not enough */
  }
  kx_imported_free(&im);
  char *ch = strstr(bvh, "CHANNELS 3 Zrotation Yrotation Xrotation");
  assert_non_null(ch);
  memcpy(ch, "CHANNELS 3 Xrotation Yrotation Zrotation", 40);
  assert_int_equal(kx_import_bvh(bvh, n, &o, &im, &err), 0);
  assert_null(extra(&im.motions[0], "bvh_rotations"));
  assert_int_equal(im.motions[0].n_extras, 0);
  kx_imported_free(&im);
  free(bvh);
}

static void test_csv_lines(void **state) {
  (void)state;
  const size_t len = 8 * MB; /* one line of "1," far past the 64 kB line limit */
  char *csv = malloc(len + 1);
  for (size_t i = 0; i < len; i += 2) csv[i] = '1', csv[i + 1] = ',';
  csv[len - 1] = '\n';
  kx_imported im;
  kx_error err;
  kx_import_options o = {0};
  long before = peak_kb();
  expect(kx_import_csv(csv, len, &o, &im, &err), &err, "line 1: longer than 65536 bytes");
  if (peak_kb() - before > 32 * 1024)
    fail_msg("peak memory grew by %ld kB", peak_kb() - before);
  free(csv);
  /* a good first row, then short and non-numeric ones: named by line */
  char row[1024] = "0,0,0.8,1,0,0,0";
  for (int i = 0; i < 29; i++) strcat(row, ",0");
  char text[4096];
  snprintf(text, sizeof text, "%s\n1,2,3\n", row);
  expect(kx_import_csv(text, strlen(text), &o, &im, &err), &err, "line 2: 3 columns");
  snprintf(text, sizeof text, "%s\n%s\n%s", row, row, row);
  text[strlen(text) - 3] = 'x';
  expect(kx_import_csv(text, strlen(text), &o, &im, &err), &err, "line 3");
  snprintf(text, sizeof text, "%s\n%s\n", row, row);
  assert_int_equal(kx_import_csv(text, strlen(text), &o, &im, &err), 0);
  assert_int_equal(im.motions[0].T, 2);
  kx_imported_free(&im);
}

/* What a reader builds is taken of the input cap before it is allocated and given back
 * with the motions; a refusal takes nothing. */
static void test_csv_reserves(void **state) {
  (void)state;
  char row[1024] = "0,0,0.8,1,0,0,0";
  for (int i = 0; i < 29; i++) strcat(row, ",0");
  char text[4096];
  snprintf(text, sizeof text, "%s\n%s\n", row, row);
  kx_imported im;
  kx_error err;
  uint64_t budget = 1000;
  kx_import_options o = {.input_left = &budget};
  expect(kx_import_csv(text, strlen(text), &o, &im, &err), &err, "over the 1000 left");
  assert_int_equal(err.code, KX_E_TOO_LARGE);
  assert_int_equal(budget, 1000);
  budget = 1 << 20;
  assert_int_equal(kx_import_csv(text, strlen(text), &o, &im, &err), 0);
  assert_true(im.reserved > 2 * 34 * 9 * 4 && budget == (1u << 20) - im.reserved);
  kx_imported_free(&im);
  assert_int_equal(budget, 1 << 20);
}

/* ---- a one-member zip, written by hand so the sizes can lie ---------------------------- */

typedef struct buf {
  uint8_t *b;
  size_t n;
} buf;

static void put(buf *z, const void *p, size_t n) {
  z->b = realloc(z->b, z->n + n);
  memcpy(z->b + z->n, p, n);
  z->n += n;
}
static void put16(buf *z, unsigned v) {
  uint8_t b[2] = {v & 255, v >> 8};
  put(z, b, 2);
}
static void put32(buf *z, uint32_t v) {
  uint8_t b[4] = {v & 255, (v >> 8) & 255, (v >> 16) & 255, v >> 24};
  put(z, b, 4);
}

static buf one_member_zip(const char *name, const uint8_t *deflated, size_t csize, uint32_t crc,
                          uint32_t usize) {
  buf z = {0};
  const unsigned nl = (unsigned)strlen(name);
  put32(&z, 0x04034b50), put16(&z, 20), put16(&z, 0), put16(&z, 8), put32(&z, 0);
  put32(&z, crc), put32(&z, (uint32_t)csize), put32(&z, usize), put16(&z, nl), put16(&z, 0);
  put(&z, name, nl);
  put(&z, deflated, csize);
  const size_t cd = z.n;
  put32(&z, 0x02014b50), put16(&z, 20), put16(&z, 20), put16(&z, 0), put16(&z, 8), put32(&z, 0);
  put32(&z, crc), put32(&z, (uint32_t)csize), put32(&z, usize), put16(&z, nl), put16(&z, 0);
  put16(&z, 0), put16(&z, 0), put16(&z, 0), put32(&z, 0), put32(&z, 0);
  put(&z, name, nl);
  const size_t cd_size = z.n - cd;
  put32(&z, 0x06054b50), put16(&z, 0), put16(&z, 0), put16(&z, 1), put16(&z, 1);
  put32(&z, (uint32_t)cd_size), put32(&z, (uint32_t)cd), put16(&z, 0);
  return z;
}

static void test_npz_deflate_bomb(void **state) {
  (void)state;
  /* 512 MB of zeros deflate to about 0.5 MB (deflate's ratio tops out near 1032:1) */
  const size_t plain = 512 * MB;
  z_stream zs = {0};
  assert_int_equal(deflateInit2(&zs, 9, Z_DEFLATED, -15, 9, Z_DEFAULT_STRATEGY), Z_OK);
  const size_t cap = plain / 500;
  uint8_t *out = malloc(cap), *zeros = calloc(1, MB);
  zs.next_out = out, zs.avail_out = (uInt)cap;
  for (size_t done = 0; done < plain; done += MB) {
    zs.next_in = zeros, zs.avail_in = MB;
    assert_int_equal(deflate(&zs, done + MB < plain ? Z_NO_FLUSH : Z_FINISH),
                     done + MB < plain ? Z_OK : Z_STREAM_END);
  }
  const size_t csize = cap - zs.avail_out;
  deflateEnd(&zs);
  uint32_t crc = (uint32_t)crc32(0, zeros, 0);
  /* the member says 1 MB: the reader inflates no more than that */
  buf z = one_member_zip("local_rot_mats.npy", out, csize, crc, (uint32_t)MB);
  kx_npz r;
  kx_error err;
  long before = peak_kb();
  expect(kx_npz_read_mem(z.b, z.n, &r, &err), &err, "npz member 'local_rot_mats.npy'");
  if (peak_kb() - before > 48 * 1024)
    fail_msg("a %zu-byte bomb raised peak memory by %ld kB", z.n, peak_kb() - before);
  char path[600];
  snprintf(path, sizeof path, "%s/bomb.npz", kx_test_tmpdir());
  FILE *f = fopen(path, "wb");
  fwrite(z.b, 1, z.n, f);
  fclose(f);
  kx_imported im;
  kx_import_options o = {0};
  expect(kx_import_file(path, KX_IMPORT_AUTO, &o, &im, &err), &err, "local_rot_mats.npy");
  if (strncmp(err.message, path, strlen(path)) != 0)
    fail_msg("not named by path: %s", err.message);
  free(z.b);
  /* a member declaring 4 GB from half a megabyte is refused before anything is inflated */
  z = one_member_zip("local_rot_mats.npy", out, csize / 8, crc, 0xFFFFFF00u);
  before = peak_kb();
  expect(kx_npz_read_mem(z.b, z.n, &r, &err), &err, "implausible uncompressed size");
  if (peak_kb() - before > 16 * 1024)
    fail_msg("peak memory grew by %ld kB", peak_kb() - before);
  free(z.b);
  free(out);
  free(zeros);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_bvh_frames_claim), cmocka_unit_test(test_bvh_kept_angles),
      cmocka_unit_test(test_csv_lines),        cmocka_unit_test(test_csv_reserves),
      cmocka_unit_test(test_npz_deflate_bomb),
  };
  return cmocka_run_group_tests(tests, kx_test_tmpdir_setup, kx_test_tmpdir_teardown);
}
