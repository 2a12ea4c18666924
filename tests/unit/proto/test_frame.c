/* KXP1 framing: the incremental decoder in every split, the direct-payload path, limits,
 * and reply frames decoded back. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <cJSON.h>

#include "kxp.h"
#include "testutil.h"

/* xorshift64*: a fixed seed makes every run the same. */
static uint64_t rng_next(uint64_t *s) {
  *s ^= *s >> 12;
  *s ^= *s << 25;
  *s ^= *s >> 27;
  return *s * UINT64_C(2685821657736338717);
}

static void append_frame(bytes *b, const char *header, const uint8_t *payload, uint64_t plen) {
  uint8_t pre[KXP_PREFIX_LEN];
  kx_frame_prefix_encode(pre, (uint32_t)strlen(header), plen);
  append(b, pre, sizeof pre);
  append(b, header, strlen(header));
  if (plen)
    append(b, payload, plen);
}

static uint8_t *pattern(size_t n, unsigned seed) {
  uint8_t *p = malloc(n ? n : 1);
  for (size_t i = 0; i < n; i++) p[i] = (uint8_t)(i * 31u + seed);
  return p;
}

static void test_prefix_encode(void **state) {
  (void)state;
  uint8_t p[KXP_PREFIX_LEN];
  kx_frame_prefix_encode(p, 0x01020304u, UINT64_C(0x1122334455667788));
  const uint8_t want[KXP_PREFIX_LEN] = {'K',  'X',  'P',  '1',  0x04, 0x03, 0x02, 0x01,
                                        0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11};
  assert_memory_equal(p, want, sizeof want);
}

static void test_one_byte_at_a_time(void **state) {
  (void)state;
  const char *hdr = "{\"op\":\"export\"}";
  uint8_t *pl = pattern(1000, 7);
  bytes b = {0};
  append_frame(&b, hdr, pl, 1000);
  kx_decoder d;
  kx_decoder_init(&d, 1024, 4096);
  kx_error err;
  kx_error_clear(&err);
  for (size_t i = 0; i < b.len; i++) {
    size_t used = 99;
    int rc = kx_decoder_feed(&d, b.buf + i, 1, &used, &err);
    assert_int_equal(used, 1);
    assert_int_equal(rc, i + 1 == b.len ? 1 : 0);
    assert_true(kx_decoder_partial(&d));
  }
  kx_frame f;
  kx_decoder_take(&d, &f);
  assert_false(kx_decoder_partial(&d));
  assert_int_equal(f.header_len, strlen(hdr));
  assert_string_equal(f.header, hdr); /* NUL-terminated */
  assert_int_equal(f.payload_len, 1000);
  assert_memory_equal(f.payload, pl, 1000);
  kx_frame_free(&f);
  kx_decoder_reset(&d);
  free(pl);
  free(b.buf);
}

/* Many frames (some with empty payloads) back to back, fed in random chunks. */
static void test_random_splits(void **state) {
  (void)state;
  uint64_t seed = UINT64_C(0x9e3779b97f4a7c15);
  for (int iter = 0; iter < 300; iter++) {
    enum { NF = 6 };
    char hdrs[NF][64];
    uint8_t *pls[NF];
    uint64_t plens[NF];
    bytes b = {0};
    for (int k = 0; k < NF; k++) {
      snprintf(hdrs[k], sizeof hdrs[k], "{\"id\":\"%d-%d\",\"pad\":\"%.*s\"}", iter, k,
               (int)(rng_next(&seed) % 20), "xxxxxxxxxxxxxxxxxxxxxxxx");
      plens[k] = rng_next(&seed) % 4 == 0 ? 0 : rng_next(&seed) % 3000;
      pls[k] = pattern(plens[k], (unsigned)(iter * 7 + k));
      append_frame(&b, hdrs[k], pls[k], plens[k]);
    }
    kx_decoder d;
    kx_decoder_init(&d, 256, 4096);
    kx_error err;
    int got = 0;
    size_t pos = 0;
    while (pos < b.len) {
      size_t chunk = 1 + rng_next(&seed) % 700;
      if (chunk > b.len - pos)
        chunk = b.len - pos;
      size_t off = 0;
      while (off < chunk) {
        size_t used = 0;
        int rc = kx_decoder_feed(&d, b.buf + pos + off, chunk - off, &used, &err);
        assert_true(rc >= 0);
        off += used;
        if (rc == 1) {
          kx_frame f;
          kx_decoder_take(&d, &f);
          assert_true(got < NF);
          assert_string_equal(f.header, hdrs[got]);
          assert_int_equal(f.payload_len, plens[got]);
          if (plens[got])
            assert_memory_equal(f.payload, pls[got], plens[got]);
          else
            assert_null(f.payload);
          kx_frame_free(&f);
          got++;
        } else {
          assert_int_equal(off, chunk); /* consumed everything it was given */
        }
      }
      pos += chunk;
    }
    assert_int_equal(got, NF);
    assert_false(kx_decoder_partial(&d));
    for (int k = 0; k < NF; k++) free(pls[k]);
    free(b.buf);
    kx_decoder_reset(&d);
  }
}

/* One read holding three frames: each feed stops exactly at a frame's end. */
static void test_pipelined(void **state) {
  (void)state;
  bytes b = {0};
  uint8_t *p1 = pattern(10, 1);
  append_frame(&b, "{\"id\":\"a\"}", p1, 10);
  append_frame(&b, "{\"id\":\"b\"}", NULL, 0);
  append_frame(&b, "{\"id\":\"c\"}", p1, 3);
  size_t len1 = KXP_PREFIX_LEN + 10 + 10, len2 = KXP_PREFIX_LEN + 10;
  kx_decoder d;
  kx_decoder_init(&d, 64, 64);
  kx_error err;
  size_t used;
  kx_frame f;

  assert_int_equal(kx_decoder_feed(&d, b.buf, b.len, &used, &err), 1);
  assert_int_equal(used, len1);
  /* Not taken yet: feeding again consumes nothing and still reports the frame. */
  size_t used2 = 7;
  assert_int_equal(kx_decoder_feed(&d, b.buf + used, b.len - used, &used2, &err), 1);
  assert_int_equal(used2, 0);
  kx_decoder_take(&d, &f);
  assert_string_equal(f.header, "{\"id\":\"a\"}");
  assert_memory_equal(f.payload, p1, 10);
  kx_frame_free(&f);

  size_t pos = used;
  assert_int_equal(kx_decoder_feed(&d, b.buf + pos, b.len - pos, &used, &err), 1);
  assert_int_equal(used, len2);
  kx_decoder_take(&d, &f);
  assert_string_equal(f.header, "{\"id\":\"b\"}");
  assert_null(f.payload);
  assert_int_equal(f.payload_len, 0);
  kx_frame_free(&f);

  pos += used;
  assert_int_equal(kx_decoder_feed(&d, b.buf + pos, b.len - pos, &used, &err), 1);
  assert_int_equal(pos + used, b.len);
  kx_decoder_take(&d, &f);
  assert_string_equal(f.header, "{\"id\":\"c\"}");
  assert_memory_equal(f.payload, p1, 3);
  kx_frame_free(&f);
  free(p1);
  free(b.buf);
}

/* A libuv alloc_cb would hand out kx_decoder_direct's pointer: the payload never goes
 * through an intermediate buffer. */
static void test_direct(void **state) {
  (void)state;
  const uint64_t plen = 5000;
  uint8_t *pl = pattern(plen, 3);
  bytes b = {0};
  append_frame(&b, "{\"op\":\"ping\"}", pl, plen);
  size_t pre = KXP_PREFIX_LEN + strlen("{\"op\":\"ping\"}");
  kx_decoder d;
  kx_decoder_init(&d, 64, 1 << 20);
  kx_error err;
  size_t used;
  uint8_t *ptr = (uint8_t *)1;

  assert_int_equal(kx_decoder_direct(&d, &ptr), 0); /* PREFIX: no direct target */
  assert_null(ptr);
  /* prefix, header and 100 payload bytes through feed */
  assert_int_equal(kx_decoder_feed(&d, b.buf, pre + 100, &used, &err), 0);
  assert_int_equal(used, pre + 100);
  assert_int_equal(d.state, KX_DEC_PAYLOAD);

  size_t n = kx_decoder_direct(&d, &ptr);
  assert_int_equal(n, plen - 100);
  assert_ptr_equal(ptr, d.cur.payload + 100);
  memcpy(ptr, b.buf + pre + 100, 2000);
  assert_int_equal(kx_decoder_advance(&d, 2000), 0);

  n = kx_decoder_direct(&d, &ptr);
  assert_int_equal(n, plen - 2100);
  memcpy(ptr, b.buf + pre + 2100, n);
  assert_int_equal(kx_decoder_advance(&d, n), 1);
  assert_int_equal(d.state, KX_DEC_DONE);
  assert_int_equal(kx_decoder_direct(&d, &ptr), 0);
  assert_int_equal(kx_decoder_advance(&d, 1), 0); /* not in PAYLOAD: ignored */

  kx_frame f;
  kx_decoder_take(&d, &f);
  assert_int_equal(f.payload_len, plen);
  assert_memory_equal(f.payload, pl, plen);
  kx_frame_free(&f);
  free(pl);
  free(b.buf);
}

static void test_payload_len_zero(void **state) {
  (void)state;
  bytes b = {0};
  append_frame(&b, "{}", NULL, 0);
  kx_decoder d;
  kx_decoder_init(&d, 64, 0); /* a zero payload limit still admits empty payloads */
  kx_error err;
  size_t used;
  assert_int_equal(kx_decoder_feed(&d, b.buf, b.len, &used, &err), 1);
  assert_int_equal(used, b.len);
  uint8_t *ptr;
  assert_int_equal(kx_decoder_direct(&d, &ptr), 0);
  kx_frame f;
  kx_decoder_take(&d, &f);
  assert_string_equal(f.header, "{}");
  assert_int_equal(f.header_len, 2);
  assert_int_equal(f.payload_len, 0);
  assert_null(f.payload);
  kx_frame_free(&f);
  free(b.buf);
}

static void expect_fail(const uint8_t *buf, size_t len, uint32_t maxh, uint64_t maxp, kx_code code,
                        size_t want_used, const char *n1, const char *n2) {
  kx_decoder d;
  kx_decoder_init(&d, maxh, maxp);
  kx_error err;
  kx_error_clear(&err);
  size_t used = 0;
  assert_int_equal(kx_decoder_feed(&d, buf, len, &used, &err), -1);
  assert_int_equal(err.code, code);
  assert_int_equal(used, want_used);
  assert_int_equal(d.state, KX_DEC_FAILED);
  if (n1)
    assert_non_null(strstr(err.message, n1));
  if (n2)
    assert_non_null(strstr(err.message, n2));
  assert_false(kx_decoder_partial(&d));
  /* Stays failed: the connection must be closed. */
  kx_error_clear(&err);
  assert_int_equal(kx_decoder_feed(&d, buf, len, &used, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_FRAME);
  kx_decoder_reset(&d);
  assert_int_equal(d.state, KX_DEC_PREFIX);
}

static void test_bad_magic(void **state) {
  (void)state;
  const char *http = "GET / HTTP/1.1\r\nHost: x\r\n\r\n";
  /* Told after the 4 magic bytes, not after 16. */
  expect_fail((const uint8_t *)http, strlen(http), 64, 64, KX_E_BAD_FRAME, 4, "magic", "KXP1");
  uint8_t p[KXP_PREFIX_LEN];
  kx_frame_prefix_encode(p, 2, 0);
  p[3] = '2'; /* KXP2 is another protocol */
  expect_fail(p, sizeof p, 64, 64, KX_E_BAD_FRAME, 4, "magic", NULL);
}

static void test_header_len_zero(void **state) {
  (void)state;
  uint8_t p[KXP_PREFIX_LEN];
  kx_frame_prefix_encode(p, 0, 0);
  expect_fail(p, sizeof p, 64, 64, KX_E_BAD_FRAME, KXP_PREFIX_LEN, "header_len", NULL);
}

static void test_too_large(void **state) {
  (void)state;
  uint8_t p[KXP_PREFIX_LEN + 4];
  memset(p, '{', sizeof p);
  kx_frame_prefix_encode(p, 101, 0);
  expect_fail(p, sizeof p, 100, 64, KX_E_TOO_LARGE, KXP_PREFIX_LEN, "header_len 101", "100");
  kx_frame_prefix_encode(p, 2, UINT64_C(1) << 40);
  expect_fail(p, sizeof p, 100, 1 << 20, KX_E_TOO_LARGE, KXP_PREFIX_LEN,
              "payload_len 1099511627776", "1048576");
  /* exactly at the limits is fine */
  kx_decoder d;
  kx_decoder_init(&d, 2, 3);
  bytes b = {0};
  append_frame(&b, "{}", (const uint8_t *)"abc", 3);
  kx_error err;
  size_t used;
  assert_int_equal(kx_decoder_feed(&d, b.buf, b.len, &used, &err), 1);
  kx_decoder_reset(&d); /* drops the untaken frame; ASan checks it is freed */
  free(b.buf);
}

/* reset in the middle of a header and of a payload frees what was allocated. */
static void test_reset_partial(void **state) {
  (void)state;
  bytes b = {0};
  uint8_t *pl = pattern(100, 1);
  append_frame(&b, "{\"op\":\"stats\"}", pl, 100);
  kx_decoder d;
  kx_decoder_init(&d, 64, 1000);
  kx_error err;
  size_t used;
  assert_int_equal(kx_decoder_feed(&d, b.buf, KXP_PREFIX_LEN + 3, &used, &err), 0);
  assert_int_equal(d.state, KX_DEC_HEADER);
  assert_true(kx_decoder_partial(&d));
  kx_decoder_reset(&d);
  assert_false(kx_decoder_partial(&d));
  assert_int_equal(kx_decoder_feed(&d, b.buf, b.len - 1, &used, &err), 0);
  assert_int_equal(d.state, KX_DEC_PAYLOAD);
  kx_decoder_reset(&d);
  /* and it decodes a whole frame afterwards */
  assert_int_equal(kx_decoder_feed(&d, b.buf, b.len, &used, &err), 1);
  kx_frame f;
  kx_decoder_take(&d, &f);
  assert_memory_equal(f.payload, pl, 100);
  kx_frame_free(&f);
  free(pl);
  free(b.buf);
}

static cJSON *decode_reply(const uint8_t *buf, size_t len) {
  kx_decoder d;
  kx_decoder_init(&d, 4096, 0);
  kx_error err;
  size_t used;
  assert_int_equal(kx_decoder_feed(&d, buf, len, &used, &err), 1);
  assert_int_equal(used, len);
  kx_frame f;
  kx_decoder_take(&d, &f);
  assert_int_equal(f.payload_len, 0);
  cJSON *j = cJSON_Parse(f.header);
  assert_non_null(j);
  kx_frame_free(&f);
  return j;
}

static void test_reply_frames(void **state) {
  (void)state;
  uint8_t *out;
  size_t n;
  const char *ok = "{\"ok\":true,\"version\":\"" KXP_VERSION "\"}";
  assert_int_equal(kx_reply_frame(ok, strlen(ok), &out, &n), 0);
  assert_int_equal(n, KXP_PREFIX_LEN + strlen(ok));
  assert_memory_equal(out + KXP_PREFIX_LEN, ok, strlen(ok));
  cJSON *j = decode_reply(out, n);
  assert_true(cJSON_IsTrue(cJSON_GetObjectItem(j, "ok")));
  cJSON_Delete(j);
  free(out);

  kx_error err;
  kx_fail(&err, KX_E_BAD_SHAPE, "global_rot_mats: expected [B,T,30,3,3], got \"x\"\n");
  assert_int_equal(kx_reply_error_frame("gen-\"42\"", &err, &out, &n), 0);
  j = decode_reply(out, n);
  assert_string_equal(cJSON_GetObjectItem(j, "id")->valuestring, "gen-\"42\"");
  assert_true(cJSON_IsFalse(cJSON_GetObjectItem(j, "ok")));
  cJSON *e = cJSON_GetObjectItem(j, "error");
  assert_string_equal(cJSON_GetObjectItem(e, "code")->valuestring, "bad_shape");
  assert_string_equal(cJSON_GetObjectItem(e, "message")->valuestring, err.message);
  cJSON_Delete(j);
  free(out);

  kx_fail(&err, KX_E_TOO_LARGE, "frame: too big");
  assert_int_equal(kx_reply_error_frame(NULL, &err, &out, &n), 0);
  j = decode_reply(out, n);
  assert_null(cJSON_GetObjectItem(j, "id"));
  assert_string_equal(cJSON_GetObjectItem(cJSON_GetObjectItem(j, "error"), "code")->valuestring,
                      "too_large");
  cJSON_Delete(j);
  free(out);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_prefix_encode), cmocka_unit_test(test_one_byte_at_a_time),
      cmocka_unit_test(test_random_splits), cmocka_unit_test(test_pipelined),
      cmocka_unit_test(test_direct),        cmocka_unit_test(test_payload_len_zero),
      cmocka_unit_test(test_bad_magic),     cmocka_unit_test(test_header_len_zero),
      cmocka_unit_test(test_too_large),     cmocka_unit_test(test_reset_partial),
      cmocka_unit_test(test_reply_frames),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
