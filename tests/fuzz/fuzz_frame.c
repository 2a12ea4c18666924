/* libFuzzer target: the frame decoder and the header validator, as a connection uses them.
 *
 * Input: byte 0 picks the decoder limits (bits 0-1), whether payload bytes go through
 * kx_decoder_direct/advance as the daemon reads them (bit 2) or kx_decoder_feed, and the
 * daemon's header-first mode (bit 3: each header is judged before its payload is kept, cut
 * to the bytes its arrays use, or dropped); byte 1 seeds the chunk sizes the stream is cut
 * into; the rest is the byte stream of a connection. Every frame taken must equal the bytes
 * it came from, and every header is parsed with kx_request_parse and gets the reply the
 * daemon would build (error reply with the echoed id, a ping reply, the unauthorized reply
 * after the token compare); every reply is decoded again and checked (valid UTF-8 JSON, id
 * echoed, code known). A parsed export is checked against the guarantees kxp.h makes
 * (arrays inside the payload, no overlaps, shapes of the skeleton). */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz_util.h"
#include "kxp.h"
#include "request.h"
#include "token.h"

static const struct {
  uint32_t max_header;
  uint64_t max_payload;
} limits[4] = {
    {1u << 20, 1u << 20}, /* large enough for any input: everything reaches the parser */
    {64, 64},
    {512, 0},
    {1, 1u << 16},
};

/* The next chunk size: mostly small (splits inside the prefix and the header), sometimes
 * everything left. */
static size_t next_chunk(uint32_t *rng, size_t left) {
  *rng = *rng * 1103515245u + 12345u;
  uint32_t r = *rng >> 16;
  size_t n;
  switch (r & 3) {
  case 0:
    n = 1;
    break;
  case 1:
    n = 1 + (r >> 2) % 17;
    break;
  case 2:
    n = 1 + (r >> 2) % 300;
    break;
  default:
    n = left;
    break;
  }
  return n < left ? n : left;
}

static void check_export(const kx_request *req, uint64_t payload_len) {
  FUZZ_CHECK(req->skeleton >= 0 && req->skeleton < KX_SKEL_COUNT);
  FUZZ_CHECK(req->J == (uint32_t)kx_skel_joints(req->skeleton));
  FUZZ_CHECK(req->B >= 1 && req->T >= 1 && req->B <= INT32_MAX && req->T <= INT32_MAX);
  FUZZ_CHECK(req->batched || req->B == 1);
  FUZZ_CHECK(req->reqopts.fps > 0 && req->reqopts.fps <= 1000);
  FUZZ_CHECK(req->output[0] != '\0' && strlen(req->output) < KX_STEM_MAX);
  FUZZ_CHECK(req->n_formats >= 1 && req->n_formats <= KX_MAX_FORMATS);
  for (int i = 0; i < req->n_formats; i++) { /* rows the skeleton supports, in table order */
    FUZZ_CHECK(req->formats[i] != NULL && req->formats[i]->export_fn != NULL);
    FUZZ_CHECK((req->formats[i]->skeletons & KX_SKEL_BIT(req->skeleton)) != 0);
    for (int k = i + 1; k < req->n_formats; k++) FUZZ_CHECK(req->formats[i] != req->formats[k]);
  }
  int n_betas;
  kx_options_floats(&req->options, "betas", &n_betas);
  FUZZ_CHECK(n_betas >= 0 && n_betas <= KX_OPT_FLOATS_MAX);
  FUZZ_CHECK(req->n_arrays >= 1 && req->n_arrays <= KX_MAX_ARRAYS);
  FUZZ_CHECK(kx_request_array(req, "local_rot_mats") || kx_request_array(req, "global_rot_mats"));
  for (int i = 0; i < req->n_arrays; i++) {
    const kx_array_desc *a = &req->arrays[i];
    FUZZ_CHECK(a->name[0] != '\0' && kx_request_array(req, a->name) == a);
    FUZZ_CHECK(a->ndim >= 1 && a->ndim <= KX_MAX_DIMS);
    unsigned __int128 nb = kx_dtype_size(a->dtype);
    FUZZ_CHECK(nb > 0);
    for (int d = 0; d < a->ndim; d++) nb *= a->shape[d];
    FUZZ_CHECK(nb == a->nbytes);
    FUZZ_CHECK(a->nbytes == 0 ||
               (a->offset <= payload_len && a->nbytes <= payload_len - a->offset));
    for (int k = 0; k < i; k++) {
      const kx_array_desc *b = &req->arrays[k];
      if (a->nbytes && b->nbytes)
        FUZZ_CHECK(a->offset >= b->offset + b->nbytes || b->offset >= a->offset + a->nbytes);
    }
    int lead = req->batched ? 2 : 1;
    if (req->batched)
      FUZZ_CHECK(a->shape[0] == req->B);
    const kx_known_array *k = kx_known_array_find(a->name);
    if (k == NULL)
      continue;
    FUZZ_CHECK(a->ndim == lead + k->nrest && a->shape[lead - 1] == req->T);
    for (int r = 0; r < k->nrest; r++) /* the last axis may have its other width ([T,6]) */
      FUZZ_CHECK(a->shape[lead + r] == (k->rest[r] == KX_KNOWN_J ? req->J : (uint64_t)k->rest[r]) ||
                 (r == k->nrest - 1 && k->rest[r] != KX_KNOWN_J &&
                  kx_known_array_width(k, a->shape[lead + r]) > 0));
  }
}

/* Parses a complete header and builds the reply the daemon would send. Returns how many
 * payload bytes the daemon would keep for it: the end of its last non-empty array for an
 * admitted export, -1 for a frame whose payload is dropped (refused, ping, stats). */
static int64_t judge_header(const char *header, uint32_t header_len, uint64_t payload_len) {
  FUZZ_CHECK(header != NULL && header[header_len] == '\0');
  static kx_request req; /* large; the target runs on one thread */
  kx_error err;
  kx_error_clear(&err);
  if (kx_request_parse(header, header_len, payload_len, &req, &err) < 0) {
    FUZZ_CHECK(!req.has_id || fuzz_utf8_valid((const uint8_t *)req.id, strlen(req.id)));
    FUZZ_CHECK(err.code != KX_E_INTERNAL); /* for bugs and out of memory only */
    fuzz_error_reply(&req, &err);
    return -1;
  }
  if (req.has_id)
    FUZZ_CHECK(fuzz_utf8_valid((const uint8_t *)req.id, strlen(req.id)));
  if (req.has_token)
    FUZZ_CHECK(strlen(req.token) < KX_TOKEN_MAX);
  const char *id = req.has_id ? req.id : NULL;
  switch (req.op) {
  case KX_OP_PING:
  case KX_OP_STATS: {
    cJSON *o = kx_reply_begin(id, 1);
    FUZZ_CHECK(o != NULL && cJSON_AddStringToObject(o, "version", KXP_VERSION) != NULL);
    uint8_t *buf;
    size_t len;
    FUZZ_CHECK(kx_reply_end(o, &buf, &len) == 0);
    fuzz_check_reply(buf, len, id, 1, NULL);
    return -1;
  }
  case KX_OP_EXPORT: {
    check_export(&req, payload_len);
    if (!req.has_token || !kx_token_equal(req.token, "s3cret")) {
      kx_fail(&err, KX_E_UNAUTHORIZED,
              req.has_token ? "token: wrong token" : "token: required by this daemon");
      fuzz_error_reply(&req, &err);
      return -1;
    }
    uint64_t keep = 0;
    for (int i = 0; i < req.n_arrays; i++)
      if (req.arrays[i].nbytes > 0 && req.arrays[i].offset + req.arrays[i].nbytes > keep)
        keep = req.arrays[i].offset + req.arrays[i].nbytes;
    FUZZ_CHECK(keep <= payload_len);
    return (int64_t)keep;
  }
  default:
    FUZZ_CHECK(!"unknown op accepted");
  }
  return -1;
}

/* The frame just taken: exactly the bytes it was decoded from (its payload cut to `keep`
 * in header-first mode). */
static void check_taken(const kx_decoder *d, const kx_frame *f, const uint8_t *at,
                        uint64_t wire_payload, int64_t keep) {
  FUZZ_CHECK(f->header != NULL && f->header[f->header_len] == '\0');
  FUZZ_CHECK(f->header_len <= d->max_header && wire_payload <= d->max_payload);
  if (keep >= 0)
    FUZZ_CHECK(f->payload_len == (uint64_t)keep);
  else
    FUZZ_CHECK(f->payload_len == wire_payload);
  uint8_t prefix[KXP_PREFIX_LEN];
  kx_frame_prefix_encode(prefix, f->header_len, wire_payload);
  FUZZ_CHECK(memcmp(prefix, at, KXP_PREFIX_LEN) == 0);
  FUZZ_CHECK(memcmp(f->header, at + KXP_PREFIX_LEN, f->header_len) == 0);
  FUZZ_CHECK(f->payload_len == 0 ||
             memcmp(f->payload, at + KXP_PREFIX_LEN + f->header_len, f->payload_len) == 0);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  if (size < 2)
    return 0;
  const uint8_t mode = data[0];
  uint32_t rng = data[1] | (uint32_t)mode << 8;
  data += 2;
  size -= 2;

  kx_decoder d;
  kx_decoder_init(&d, limits[mode & 3].max_header, limits[mode & 3].max_payload);
  const int direct = (mode & 4) != 0;
  /* bit 3: the daemon's header-first mode (judge the header, then keep or drop the payload) */
  const int header_first = (mode & 8) != 0;
  if (header_first)
    kx_decoder_header_first(&d);
  size_t pos = 0, frame_start = 0;
  uint64_t frames = 0, wire_payload = 0, frame_end = 0;
  int64_t keep = -1; /* header-first: payload bytes kept for the frame under way */
  int judged = 0;    /* header-first: the frame under way had its header judged */
  while (pos < size) {
    size_t chunk = next_chunk(&rng, size - pos);
    uint8_t *dst = NULL;
    size_t room = kx_decoder_direct(&d, &dst);
    int rc;
    kx_error err;
    kx_error_clear(&err);
    if (direct && room > 0) {
      FUZZ_CHECK(dst != NULL);
      size_t n = chunk < room ? chunk : room;
      memcpy(dst, data + pos, n);
      pos += n;
      rc = kx_decoder_advance(&d, n);
    } else {
      size_t used = 0;
      rc = kx_decoder_feed(&d, data + pos, chunk, &used, &err);
      FUZZ_CHECK(used <= chunk);
      /* feed stops early only with a result, or at the end of a dropped frame */
      FUZZ_CHECK(rc != 0 || used == chunk || (header_first && d.frames == frames + 1));
      pos += used;
    }
    if (judged)
      FUZZ_CHECK(pos <= frame_end); /* nothing of the next frame is taken with this one */
    if (rc == 2) {
      /* header-first: a complete header, nothing allocated for the payload yet */
      FUZZ_CHECK(header_first && d.state == KX_DEC_HEADER_READY && d.cur.payload == NULL);
      FUZZ_CHECK(kx_decoder_frame_bytes(&d) == pos - frame_start);
      FUZZ_CHECK(memcmp(d.cur.header, data + frame_start + KXP_PREFIX_LEN, d.cur.header_len) == 0);
      size_t again = 1;
      FUZZ_CHECK(kx_decoder_feed(&d, data + pos, size - pos, &again, &err) == 2 && again == 0);
      wire_payload = d.cur.payload_len;
      frame_end = frame_start + KXP_PREFIX_LEN + d.cur.header_len + wire_payload;
      judged = 1;
      keep = judge_header(d.cur.header, d.cur.header_len, wire_payload);
      if (keep >= 0) {
        FUZZ_CHECK(kx_decoder_accept(&d, (uint64_t)keep, &err) == 0);
      } else {
        kx_decoder_discard(&d);
        FUZZ_CHECK(d.cur.header == NULL);
      }
      if (d.frames == frames + 1) { /* an empty payload dropped: the frame is over */
        FUZZ_CHECK(d.state == KX_DEC_PREFIX && !kx_decoder_partial(&d));
        frames++;
        frame_start = pos;
        judged = 0;
      }
      continue;
    }
    if (rc == 0 && header_first && d.frames == frames + 1) {
      /* a dropped payload ran to its end */
      FUZZ_CHECK(judged && pos == frame_end && keep < 0 && !kx_decoder_partial(&d));
      frames++;
      frame_start = pos;
      judged = 0;
    } else if (rc == 0) {
      FUZZ_CHECK(d.frames == frames);
      if (d.state != KX_DEC_DONE) /* (DONE counts the kept payload, not the dropped tail) */
        FUZZ_CHECK(kx_decoder_frame_bytes(&d) == pos - frame_start);
    } else if (rc == 1) {
      FUZZ_CHECK(kx_decoder_partial(&d));
      kx_frame f;
      if (!header_first)
        wire_payload = d.cur.payload_len;
      kx_decoder_take(&d, &f);
      FUZZ_CHECK(!kx_decoder_partial(&d) && d.frames == ++frames);
      FUZZ_CHECK(KXP_PREFIX_LEN + (uint64_t)f.header_len + wire_payload == pos - frame_start);
      check_taken(&d, &f, data + frame_start, wire_payload, header_first ? keep : -1);
      if (!header_first)
        judge_header(f.header, f.header_len, f.payload_len);
      kx_frame_free(&f);
      frame_start = pos;
      judged = 0;
    } else if (rc < 0) {
      /* a frame error: one reply without id, then the connection closes */
      FUZZ_CHECK(err.code == KX_E_BAD_FRAME || err.code == KX_E_TOO_LARGE);
      fuzz_error_reply(NULL, &err);
      size_t used = 0;
      FUZZ_CHECK(kx_decoder_feed(&d, data, size, &used, &err) < 0 && used == 0);
      break;
    }
  }
  kx_decoder_reset(&d);
  FUZZ_CHECK(!kx_decoder_partial(&d));
  return 0;
}
