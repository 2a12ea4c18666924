/* libFuzzer target: the frame decoder and the header validator, as a connection uses them.
 *
 * Input: byte 0 picks the decoder limits and whether payload bytes go through
 * kx_decoder_direct/advance (as the daemon reads them) or kx_decoder_feed; byte 1 seeds the
 * chunk sizes the stream is cut into; the rest is the byte stream of a connection. Every
 * complete frame must equal the bytes it came from, is parsed with kx_request_parse, and gets
 * the reply the daemon would build (error reply with the echoed id, a ping reply, the
 * unauthorized reply after the token compare); every reply is decoded again and checked
 * (valid UTF-8 JSON, id echoed, code known). A parsed export is checked against the
 * guarantees kxp.h makes (arrays inside the payload, no overlaps, shapes of the skeleton). */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "fuzz_util.h"
#include "kxp.h"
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
  FUZZ_CHECK(req->fps > 0 && req->fps <= 1000);
  FUZZ_CHECK(req->output[0] != '\0' && strlen(req->output) < KX_STEM_MAX);
  FUZZ_CHECK(req->n_formats >= 0 && req->n_formats <= KX_MAX_FORMATS);
  FUZZ_CHECK(req->formats_given || req->n_formats == 0);
  for (int i = 0; i < req->n_formats; i++)
    for (int k = i + 1; k < req->n_formats; k++)
      FUZZ_CHECK(strcmp(req->formats[i], req->formats[k]) != 0);
  FUZZ_CHECK(req->n_betas >= 0 && req->n_betas <= KX_MAX_BETAS);
  FUZZ_CHECK(req->n_arrays >= 1 && req->n_arrays <= KX_MAX_ARRAYS);
  FUZZ_CHECK(kx_request_array(req, "local_rot_mats") || kx_request_array(req, "global_rot_mats"));
  for (int i = 0; i < req->n_arrays; i++) {
    const kx_array_desc *a = &req->arrays[i];
    FUZZ_CHECK(a->name[0] != '\0' && kx_request_array(req, a->name) == a);
    FUZZ_CHECK(a->ndim >= 1 && a->ndim <= KX_MAX_DIMS);
    unsigned __int128 nb = kx_dtype_size(a->dtype);
    FUZZ_CHECK(nb > 0);
    for (int d = 0; d < a->ndim; d++)
      nb *= a->shape[d];
    FUZZ_CHECK(nb == a->nbytes);
    FUZZ_CHECK(a->nbytes == 0 || (a->offset <= payload_len && a->nbytes <= payload_len - a->offset));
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
    for (int r = 0; r < k->nrest; r++)
      FUZZ_CHECK(a->shape[lead + r] == (k->rest[r] == KX_KNOWN_J ? req->J : (uint64_t)k->rest[r]));
  }
}

static void handle_frame(const kx_frame *f) {
  FUZZ_CHECK(f->header != NULL && f->header[f->header_len] == '\0');
  static kx_request req; /* large; the target runs on one thread */
  kx_error err;
  kx_error_clear(&err);
  if (kx_request_parse(f->header, f->header_len, f->payload_len, &req, &err) < 0) {
    FUZZ_CHECK(!req.has_id || fuzz_utf8_valid((const uint8_t *)req.id, strlen(req.id)));
    FUZZ_CHECK(err.code != KX_E_INTERNAL); /* for bugs and out of memory only */
    fuzz_error_reply(&req, &err);
    return;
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
    break;
  }
  case KX_OP_EXPORT:
    check_export(&req, f->payload_len);
    if (!req.has_token || !kx_token_equal(req.token, "s3cret")) {
      kx_fail(&err, KX_E_UNAUTHORIZED,
              req.has_token ? "token: wrong token" : "token: required by this daemon");
      fuzz_error_reply(&req, &err);
    }
    break;
  default:
    FUZZ_CHECK(!"unknown op accepted");
  }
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
  size_t pos = 0, frame_start = 0;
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
      FUZZ_CHECK(rc != 0 || used == chunk);
      pos += used;
    }
    if (rc == 1) {
      FUZZ_CHECK(kx_decoder_partial(&d));
      kx_frame f;
      kx_decoder_take(&d, &f);
      FUZZ_CHECK(!kx_decoder_partial(&d));
      /* the frame is exactly the bytes it was decoded from */
      uint64_t flen = KXP_PREFIX_LEN + (uint64_t)f.header_len + f.payload_len;
      FUZZ_CHECK(flen == pos - frame_start);
      uint8_t prefix[KXP_PREFIX_LEN];
      kx_frame_prefix_encode(prefix, f.header_len, f.payload_len);
      FUZZ_CHECK(memcmp(prefix, data + frame_start, KXP_PREFIX_LEN) == 0);
      FUZZ_CHECK(memcmp(f.header, data + frame_start + KXP_PREFIX_LEN, f.header_len) == 0);
      FUZZ_CHECK(f.payload_len == 0 ||
                 memcmp(f.payload, data + frame_start + KXP_PREFIX_LEN + f.header_len,
                        f.payload_len) == 0);
      FUZZ_CHECK(f.header_len <= d.max_header && f.payload_len <= d.max_payload);
      handle_frame(&f);
      kx_frame_free(&f);
      frame_start = pos;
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
