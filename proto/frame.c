/* KXP1 framing: 16-byte prefix (magic, u32 LE header_len, u64 LE payload_len), then the
 * JSON header and the binary payload. The decoder is incremental: bytes may arrive in any
 * split, and the payload is read straight into its final buffer. */
#include <inttypes.h>
#include <stdlib.h>
#include <string.h>

#include "kxp.h"

static uint32_t get_u32le(const uint8_t *p) {
  return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

static uint64_t get_u64le(const uint8_t *p) {
  return (uint64_t)get_u32le(p) | (uint64_t)get_u32le(p + 4) << 32;
}

static void put_u32le(uint8_t *p, uint32_t v) {
  for (int i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}

static void put_u64le(uint8_t *p, uint64_t v) {
  for (int i = 0; i < 8; i++) p[i] = (uint8_t)(v >> (8 * i));
}

void kx_frame_prefix_encode(uint8_t out[KXP_PREFIX_LEN], uint32_t header_len,
                            uint64_t payload_len) {
  memcpy(out, KXP_MAGIC, 4);
  put_u32le(out + 4, header_len);
  put_u64le(out + 8, payload_len);
}

void kx_frame_free(kx_frame *f) {
  if (f == NULL)
    return;
  free(f->header);
  free(f->payload);
  memset(f, 0, sizeof *f);
}

void kx_decoder_init(kx_decoder *d, uint32_t max_header, uint64_t max_payload) {
  memset(d, 0, sizeof *d);
  d->max_header = max_header;
  d->max_payload = max_payload;
  d->state = KX_DEC_PREFIX;
}

void kx_decoder_reset(kx_decoder *d) {
  kx_frame_free(&d->cur);
  d->have = 0;
  d->state = KX_DEC_PREFIX;
}

static int dec_fail(kx_decoder *d) {
  kx_frame_free(&d->cur);
  d->have = 0;
  d->state = KX_DEC_FAILED;
  return -1;
}

/* Checks the magic as soon as its 4 bytes are in, so a stray client (an HTTP request, say)
 * is told at once rather than after 16 bytes. */
static int check_magic(kx_decoder *d, kx_error *err) {
  if (memcmp(d->prefix, KXP_MAGIC, 4) == 0)
    return 0;
  const uint8_t *m = d->prefix;
  kx_fail(err, KX_E_BAD_FRAME,
          "frame: bad magic %02x %02x %02x %02x, expected \"KXP1\" (4b 58 50 31)", m[0], m[1], m[2],
          m[3]);
  return dec_fail(d);
}

/* The prefix is complete: validate lengths, allocate the header. */
static int prefix_done(kx_decoder *d, kx_error *err) {
  uint32_t hlen = get_u32le(d->prefix + 4);
  uint64_t plen = get_u64le(d->prefix + 8);
  if (hlen == 0) {
    kx_fail(err, KX_E_BAD_FRAME, "frame: header_len is 0, a header is required");
    return dec_fail(d);
  }
  if (hlen > d->max_header) {
    kx_fail(err, KX_E_TOO_LARGE,
            "frame: header_len %" PRIu32 " exceeds the limit of %" PRIu32 " bytes", hlen,
            d->max_header);
    return dec_fail(d);
  }
  if (plen > d->max_payload || plen > (uint64_t)(SIZE_MAX - 1)) {
    kx_fail(err, KX_E_TOO_LARGE,
            "frame: payload_len %" PRIu64 " exceeds the limit of %" PRIu64 " bytes", plen,
            d->max_payload);
    return dec_fail(d);
  }
#if SIZE_MAX <= UINT32_MAX /* header_len + 1 must fit size_t */
  if (hlen == UINT32_MAX) {
    kx_fail(err, KX_E_TOO_LARGE, "frame: header_len %" PRIu32 " too large", hlen);
    return dec_fail(d);
  }
#endif
  d->cur.header = malloc((size_t)hlen + 1);
  if (d->cur.header == NULL) {
    kx_fail(err, KX_E_INTERNAL, "frame: out of memory for a %" PRIu32 "-byte header", hlen);
    return dec_fail(d);
  }
  d->cur.header_len = hlen;
  d->cur.payload_len = plen;
  d->have = 0;
  d->state = KX_DEC_HEADER;
  return 0;
}

void kx_decoder_header_first(kx_decoder *d) { d->header_first = 1; }

/* The header is complete: NUL-terminate it and allocate the payload (none when empty); in
 * header-first mode, stop here until the caller has judged the header. */
static int header_done(kx_decoder *d, kx_error *err) {
  d->cur.header[d->cur.header_len] = '\0';
  d->have = 0;
  if (d->header_first) {
    d->state = KX_DEC_HEADER_READY;
    return 0;
  }
  if (d->cur.payload_len == 0) {
    d->cur.payload = NULL;
    d->state = KX_DEC_DONE;
    return 0;
  }
  d->cur.payload = malloc((size_t)d->cur.payload_len);
  if (d->cur.payload == NULL) {
    kx_fail(err, KX_E_INTERNAL, "frame: out of memory for a %" PRIu64 "-byte payload",
            d->cur.payload_len);
    return dec_fail(d);
  }
  d->state = KX_DEC_PAYLOAD;
  return 0;
}

/* The stored part of an accepted payload is complete: done, or drop the unused tail. */
static void kept_done(kx_decoder *d) {
  d->state = d->have == d->cur.payload_len ? KX_DEC_DONE : KX_DEC_DISCARD;
}

int kx_decoder_accept(kx_decoder *d, uint64_t keep, kx_error *err) {
  if (d->state != KX_DEC_HEADER_READY)
    return kx_fail(err, KX_E_INTERNAL, "frame: no header waiting for a decision");
  if (keep > d->cur.payload_len)
    keep = d->cur.payload_len;
  if (keep > 0) {
    d->cur.payload = malloc((size_t)keep);
    if (d->cur.payload == NULL) /* still HEADER_READY: the caller may discard instead */
      return kx_fail(err, KX_E_INTERNAL, "frame: out of memory for a %" PRIu64 "-byte payload",
                     keep);
  }
  d->keep = keep;
  d->have = 0;
  d->state = KX_DEC_PAYLOAD;
  if (keep == 0)
    kept_done(d);
  return 0;
}

/* A discarded frame is over: back to the next prefix. */
static void discard_done(kx_decoder *d) {
  kx_frame_free(&d->cur);
  d->have = 0;
  d->state = KX_DEC_PREFIX;
  d->frames++;
}

void kx_decoder_discard(kx_decoder *d) {
  if (d->state != KX_DEC_HEADER_READY)
    return;
  d->keep = 0;         /* the whole frame goes */
  free(d->cur.header); /* judged: not needed any more */
  d->cur.header = NULL;
  d->have = 0;
  d->state = KX_DEC_DISCARD;
  if (d->cur.payload_len == 0)
    discard_done(d);
}

uint64_t kx_decoder_frame_bytes(const kx_decoder *d) {
  switch (d->state) {
  case KX_DEC_PREFIX:
    return d->have;
  case KX_DEC_HEADER:
    return KXP_PREFIX_LEN + (uint64_t)d->have;
  case KX_DEC_HEADER_READY:
    return KXP_PREFIX_LEN + (uint64_t)d->cur.header_len;
  case KX_DEC_PAYLOAD:
  case KX_DEC_DISCARD:
  case KX_DEC_DONE:
    return KXP_PREFIX_LEN + (uint64_t)d->cur.header_len +
           (d->state == KX_DEC_DONE ? d->cur.payload_len : (uint64_t)d->have);
  default:
    return 0;
  }
}

static size_t min_sz(size_t a, uint64_t b) { return (uint64_t)a < b ? a : (size_t)b; }

int kx_decoder_feed(kx_decoder *d, const uint8_t *buf, size_t len, size_t *consumed,
                    kx_error *err) {
  size_t pos = 0;
  int rc = 0;
  while (rc == 0) {
    if (d->state == KX_DEC_DONE) {
      rc = 1;
      break;
    }
    if (d->state == KX_DEC_HEADER_READY) {
      rc = 2; /* the caller judges the header first */
      break;
    }
    if (d->state == KX_DEC_FAILED) {
      kx_fail(err, KX_E_BAD_FRAME, "frame: decoder already failed; the connection must close");
      rc = -1;
      break;
    }
    if (pos == len)
      break;
    size_t n;
    switch (d->state) {
    case KX_DEC_PREFIX: {
      /* the magic first, on its own, so nothing past it is consumed when it is wrong */
      n = min_sz(len - pos, (d->have < 4 ? 4 : KXP_PREFIX_LEN) - d->have);
      memcpy(d->prefix + d->have, buf + pos, n);
      d->have += n;
      pos += n;
      if (d->have == 4 && check_magic(d, err) < 0)
        rc = -1;
      else if (d->have == KXP_PREFIX_LEN && prefix_done(d, err) < 0)
        rc = -1;
      break;
    }
    case KX_DEC_HEADER:
      n = min_sz(len - pos, (uint64_t)d->cur.header_len - d->have);
      memcpy(d->cur.header + d->have, buf + pos, n);
      d->have += n;
      pos += n;
      if (d->have == d->cur.header_len && header_done(d, err) < 0)
        rc = -1;
      break;
    case KX_DEC_PAYLOAD:
      n = min_sz(len - pos, (d->header_first ? d->keep : d->cur.payload_len) - d->have);
      memcpy(d->cur.payload + d->have, buf + pos, n);
      d->have += n;
      pos += n;
      if (!d->header_first && d->have == d->cur.payload_len)
        d->state = KX_DEC_DONE;
      else if (d->header_first && d->have == d->keep)
        kept_done(d);
      break;
    case KX_DEC_DISCARD: /* a refused frame, or the unused tail of an accepted one */
      n = min_sz(len - pos, d->cur.payload_len - d->have);
      d->have += n;
      pos += n;
      if (d->have == d->cur.payload_len) {
        if (d->cur.header != NULL) { /* accepted: the frame is complete, to be taken */
          d->cur.payload_len = d->keep;
          d->state = KX_DEC_DONE;
          break;
        }
        discard_done(d);
        goto out; /* stop at the end of a frame, as for a complete one */
      }
      break;
    default:
      break;
    }
  }
out:
  if (consumed != NULL)
    *consumed = pos;
  return rc;
}

void kx_decoder_take(kx_decoder *d, kx_frame *out) {
  if (d->state == KX_DEC_DONE) {
    *out = d->cur;
    d->frames++;
  } else {
    memset(out, 0, sizeof *out);
    kx_frame_free(&d->cur);
  }
  memset(&d->cur, 0, sizeof d->cur);
  d->have = 0;
  d->state = KX_DEC_PREFIX;
}

/* Payload bytes stored in the PAYLOAD state. */
static uint64_t stored_len(const kx_decoder *d) {
  return d->header_first ? d->keep : d->cur.payload_len;
}

size_t kx_decoder_direct(kx_decoder *d, uint8_t **ptr) {
  if (d->state != KX_DEC_PAYLOAD) {
    *ptr = NULL;
    return 0;
  }
  *ptr = d->cur.payload + d->have;
  return (size_t)(stored_len(d) - d->have);
}

int kx_decoder_advance(kx_decoder *d, size_t n) {
  if (d->state != KX_DEC_PAYLOAD)
    return 0;
  uint64_t left = stored_len(d) - d->have;
  d->have += (uint64_t)n < left ? n : (size_t)left;
  if (d->have < stored_len(d))
    return 0;
  if (d->header_first)
    kept_done(d); /* the tail, if any, is dropped as it arrives through feed */
  else
    d->state = KX_DEC_DONE;
  return d->state == KX_DEC_DONE;
}

int kx_decoder_partial(const kx_decoder *d) {
  switch (d->state) {
  case KX_DEC_PREFIX:
    return d->have > 0;
  case KX_DEC_HEADER:
  case KX_DEC_HEADER_READY:
  case KX_DEC_PAYLOAD:
  case KX_DEC_DISCARD:
  case KX_DEC_DONE: /* a whole frame not yet taken is still unfinished business */
    return 1;
  default:
    return 0;
  }
}
