/* The decoder's header-first mode (what the daemon uses): nothing is allocated for a payload
 * before the caller has judged the header; a refused payload is consumed into nothing; an
 * accepted one keeps only the bytes asked for; frames are counted; random splits and the
 * direct path agree with one-shot feeding. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "kxp.h"
#include "testutil.h"

static void append_frame(bytes *b, const char *header, uint64_t plen, unsigned seed) {
  uint8_t pre[KXP_PREFIX_LEN];
  kx_frame_prefix_encode(pre, (uint32_t)strlen(header), plen);
  append(b, pre, sizeof pre);
  append(b, header, strlen(header));
  for (uint64_t i = 0; i < plen; i++) {
    uint8_t v = (uint8_t)(i * 31u + seed);
    append(b, &v, 1);
  }
}

static uint64_t rng_next(uint64_t *s) {
  *s ^= *s >> 12;
  *s ^= *s << 25;
  *s ^= *s >> 27;
  return *s * UINT64_C(2685821657736338717);
}

/* A header waits for a decision: feed returns 2 without consuming more, with no payload. */
static void test_stops_at_header(void **state) {
  (void)state;
  bytes b = {0};
  append_frame(&b, "{\"op\":\"export\"}", 1000, 1);
  kx_decoder d;
  kx_decoder_init(&d, 1024, 1 << 20);
  kx_decoder_header_first(&d);
  kx_error err;
  size_t used = 0;
  assert_int_equal(kx_decoder_feed(&d, b.buf, b.len, &used, &err), 2);
  assert_int_equal(used, KXP_PREFIX_LEN + 15);
  assert_int_equal(d.state, KX_DEC_HEADER_READY);
  assert_null(d.cur.payload);
  assert_string_equal(d.cur.header, "{\"op\":\"export\"}");
  assert_int_equal(d.cur.payload_len, 1000);
  assert_int_equal(kx_decoder_frame_bytes(&d), KXP_PREFIX_LEN + 15);
  assert_true(kx_decoder_partial(&d));
  size_t again = 99;
  assert_int_equal(kx_decoder_feed(&d, b.buf + used, b.len - used, &again, &err), 2);
  assert_int_equal(again, 0);
  uint8_t *p;
  assert_int_equal(kx_decoder_direct(&d, &p), 0); /* nothing to read into yet */
  kx_decoder_reset(&d);
  free(b.buf);
}

/* A discarded payload is consumed, the decoder stops at the frame's end and counts it, and
 * the next frame decodes normally. */
static void test_discard_then_next(void **state) {
  (void)state;
  bytes b = {0};
  append_frame(&b, "{\"op\":\"export\",\"id\":\"a\"}", 5000, 2);
  append_frame(&b, "{\"op\":\"ping\"}", 0, 0);
  kx_decoder d;
  kx_decoder_init(&d, 1024, 1 << 20);
  kx_decoder_header_first(&d);
  kx_error err;
  size_t off = 0, used = 0;
  assert_int_equal(kx_decoder_feed(&d, b.buf, b.len, &used, &err), 2);
  off += used;
  kx_decoder_discard(&d);
  assert_int_equal(d.state, KX_DEC_DISCARD);
  assert_null(d.cur.header);
  assert_int_equal(kx_decoder_feed(&d, b.buf + off, 100, &used, &err), 0);
  assert_int_equal(used, 100);
  assert_int_equal(kx_decoder_frame_bytes(&d), KXP_PREFIX_LEN + 24 + 100);
  off += used;
  /* the rest of the payload and the whole next frame: feed stops at the payload's end */
  assert_int_equal(kx_decoder_feed(&d, b.buf + off, b.len - off, &used, &err), 0);
  assert_int_equal(used, 4900);
  assert_int_equal(d.frames, 1);
  assert_false(kx_decoder_partial(&d));
  off += used;
  assert_int_equal(kx_decoder_feed(&d, b.buf + off, b.len - off, &used, &err), 2);
  assert_int_equal(d.cur.payload_len, 0);
  kx_decoder_discard(&d); /* an empty payload: over at once */
  assert_int_equal(d.state, KX_DEC_PREFIX);
  assert_int_equal(d.frames, 2);
  assert_int_equal(off + used, b.len);
  free(b.buf);
}

/* Accepting keeps `keep` bytes and drops the tail; the frame then has payload_len keep. */
static void test_accept_keeps_prefix_of_payload(void **state) {
  (void)state;
  bytes b = {0};
  append_frame(&b, "{\"op\":\"export\"}", 3000, 3);
  append_frame(&b, "{\"op\":\"x\"}", 10, 4);
  kx_decoder d;
  kx_decoder_init(&d, 1024, 1 << 20);
  kx_decoder_header_first(&d);
  kx_error err;
  size_t used;
  assert_int_equal(kx_decoder_feed(&d, b.buf, b.len, &used, &err), 2);
  size_t off = used;
  assert_int_equal(kx_decoder_accept(&d, 1200, &err), 0);
  assert_int_equal(d.state, KX_DEC_PAYLOAD);
  /* the direct path offers exactly the kept bytes */
  uint8_t *p;
  size_t n = kx_decoder_direct(&d, &p);
  assert_int_equal(n, 1200);
  memcpy(p, b.buf + off, 700);
  assert_int_equal(kx_decoder_advance(&d, 700), 0);
  off += 700;
  assert_int_equal(kx_decoder_feed(&d, b.buf + off, 500, &used, &err), 0);
  off += used;
  assert_int_equal(d.state, KX_DEC_DISCARD); /* the tail no array uses */
  assert_int_equal(kx_decoder_direct(&d, &p), 0);
  assert_int_equal(kx_decoder_feed(&d, b.buf + off, b.len - off, &used, &err), 1);
  assert_int_equal(used, 1800);
  off += used;
  kx_frame f;
  kx_decoder_take(&d, &f);
  assert_int_equal(d.frames, 1);
  assert_int_equal(f.payload_len, 1200);
  assert_memory_equal(f.payload, b.buf + KXP_PREFIX_LEN + 15, 1200);
  assert_string_equal(f.header, "{\"op\":\"export\"}");
  kx_frame_free(&f);
  /* keep 0 with a payload: nothing allocated, the frame still ends as complete */
  assert_int_equal(kx_decoder_feed(&d, b.buf + off, b.len - off, &used, &err), 2);
  off += used;
  assert_int_equal(kx_decoder_accept(&d, 0, &err), 0);
  assert_null(d.cur.payload);
  assert_int_equal(kx_decoder_feed(&d, b.buf + off, b.len - off, &used, &err), 1);
  kx_decoder_take(&d, &f);
  assert_int_equal(f.payload_len, 0);
  assert_null(f.payload);
  kx_frame_free(&f);
  /* keep larger than the payload is clamped */
  bytes c = {0};
  append_frame(&c, "{}", 8, 5);
  assert_int_equal(kx_decoder_feed(&d, c.buf, c.len, &used, &err), 2);
  assert_int_equal(kx_decoder_accept(&d, 1 << 20, &err), 0);
  assert_int_equal(kx_decoder_feed(&d, c.buf + used, c.len - used, &used, &err), 1);
  kx_decoder_take(&d, &f);
  assert_int_equal(f.payload_len, 8);
  assert_memory_equal(f.payload, c.buf + KXP_PREFIX_LEN + 2, 8);
  kx_frame_free(&f);
  free(c.buf);
  free(b.buf);
}

/* accept and discard outside HEADER_READY do nothing harmful. */
static void test_decisions_out_of_state(void **state) {
  (void)state;
  kx_decoder d;
  kx_decoder_init(&d, 1024, 1 << 20);
  kx_decoder_header_first(&d);
  kx_error err;
  assert_int_equal(kx_decoder_accept(&d, 10, &err), -1);
  assert_int_equal(err.code, KX_E_INTERNAL);
  kx_decoder_discard(&d);
  assert_int_equal(d.state, KX_DEC_PREFIX);
  /* limits still apply before any header is judged */
  uint8_t pre[KXP_PREFIX_LEN];
  kx_frame_prefix_encode(pre, 10, (UINT64_C(1) << 20) + 1);
  size_t used;
  assert_int_equal(kx_decoder_feed(&d, pre, sizeof pre, &used, &err), -1);
  assert_int_equal(err.code, KX_E_TOO_LARGE);
}

/* Random frames in random splits, each accepted (random keep) or discarded by a rule known
 * in advance: the kept bytes and the frame count match. */
static void test_random_splits(void **state) {
  (void)state;
  uint64_t seed = UINT64_C(0x243f6a8885a308d3);
  for (int iter = 0; iter < 300; iter++) {
    enum { NF = 6 };
    bytes b = {0};
    uint64_t plen[NF], keep[NF];
    size_t start[NF];
    int accept[NF];
    for (int i = 0; i < NF; i++) {
      plen[i] = rng_next(&seed) % 3 == 0 ? 0 : rng_next(&seed) % 4000;
      accept[i] = (int)(rng_next(&seed) % 2);
      keep[i] = plen[i] == 0 ? 0 : rng_next(&seed) % (plen[i] + 1);
      char hdr[64];
      snprintf(hdr, sizeof hdr, "{\"op\":\"export\",\"id\":\"f%d\"}", i);
      start[i] = b.len + KXP_PREFIX_LEN + strlen(hdr);
      append_frame(&b, hdr, plen[i], (unsigned)i);
    }
    kx_decoder d;
    kx_decoder_init(&d, 1024, 1 << 20);
    kx_decoder_header_first(&d);
    kx_error err;
    size_t off = 0;
    int cur = 0, taken = 0;
    while (off < b.len || d.state == KX_DEC_HEADER_READY || d.state == KX_DEC_DONE) {
      size_t chunk = 1 + (size_t)(rng_next(&seed) % 700);
      if (chunk > b.len - off)
        chunk = b.len - off;
      uint8_t *p;
      size_t direct = kx_decoder_direct(&d, &p);
      size_t used = 0;
      int rc;
      if (direct > 0 && rng_next(&seed) % 2) {
        size_t n = chunk < direct ? chunk : direct;
        memcpy(p, b.buf + off, n);
        rc = kx_decoder_advance(&d, n);
        used = n;
      } else {
        rc = kx_decoder_feed(&d, b.buf + off, chunk, &used, &err);
      }
      assert_true(rc >= 0);
      off += used;
      if (rc == 2) {
        assert_true(cur < NF);
        assert_int_equal(d.cur.payload_len, plen[cur]);
        if (accept[cur]) {
          assert_int_equal(kx_decoder_accept(&d, keep[cur], &err), 0);
        } else {
          kx_decoder_discard(&d);
          cur++;
        }
      } else if (rc == 1) {
        kx_frame f;
        kx_decoder_take(&d, &f);
        assert_int_equal(f.payload_len, keep[cur]);
        if (keep[cur] > 0)
          assert_memory_equal(f.payload, b.buf + start[cur], keep[cur]);
        kx_frame_free(&f);
        taken++;
        cur++;
      }
    }
    assert_int_equal(cur, NF);
    assert_int_equal(d.frames, NF);
    assert_false(kx_decoder_partial(&d));
    int want_taken = 0;
    for (int i = 0; i < NF; i++) want_taken += accept[i];
    assert_int_equal(taken, want_taken);
    free(b.buf);
  }
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_stops_at_header),
      cmocka_unit_test(test_discard_then_next),
      cmocka_unit_test(test_accept_keeps_prefix_of_payload),
      cmocka_unit_test(test_decisions_out_of_state),
      cmocka_unit_test(test_random_splits),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
