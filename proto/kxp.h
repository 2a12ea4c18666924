/* KXP1 wire protocol: frames and reply frames (the error codes are kx_error.h's).
 * Shared by the daemon and the client; knows nothing about sockets or formats. */
#ifndef KXP_H
#define KXP_H

#include <stddef.h>
#include <stdint.h>

#include "common/kx_error.h"

#define KXP_MAGIC "KXP1"
#define KXP_PREFIX_LEN 16
#define KXP_VERSION "0.1.0"

/* ---- frames ---------------------------------------------------------- */

/* A complete frame. header is NUL-terminated (header_len excludes the NUL).
 * Both buffers are malloc'd and owned by whoever holds the frame. */
typedef struct kx_frame {
  char *header;
  uint32_t header_len;
  uint8_t *payload;
  uint64_t payload_len;
} kx_frame;

void kx_frame_free(kx_frame *f);

/* Writes the 16-byte prefix. */
void kx_frame_prefix_encode(uint8_t out[KXP_PREFIX_LEN], uint32_t header_len, uint64_t payload_len);

typedef enum {
  KX_DEC_PREFIX,
  KX_DEC_HEADER,
  KX_DEC_PAYLOAD,
  KX_DEC_DONE,
  KX_DEC_FAILED,
  KX_DEC_HEADER_READY, /* header-first mode: header complete, payload not yet allocated */
  KX_DEC_DISCARD       /* header-first mode: payload bytes consumed and dropped */
} kx_dec_state;

/* Incremental decoder: accepts bytes in any split. */
typedef struct kx_decoder {
  uint32_t max_header;
  uint64_t max_payload;
  kx_dec_state state;
  uint8_t prefix[KXP_PREFIX_LEN];
  size_t have; /* bytes of the current part already received */
  kx_frame cur;
  int header_first; /* see kx_decoder_header_first */
  uint64_t keep;    /* header-first: payload bytes stored (kx_decoder_accept), the rest dropped */
  uint64_t frames;  /* frames finished so far: taken, or discarded to their end */
} kx_decoder;

void kx_decoder_init(kx_decoder *d, uint32_t max_header, uint64_t max_payload);
void kx_decoder_reset(kx_decoder *d); /* frees a partial frame */
/* Consumes up to len bytes, stopping at the end of a frame.
 * Returns 1 when a frame is complete (take it with kx_decoder_take before feeding more),
 * 0 when more bytes are needed, -1 on a frame error (bad_frame / too_large in *err;
 * the decoder is then FAILED and the connection should be closed). */
int kx_decoder_feed(kx_decoder *d, const uint8_t *buf, size_t len, size_t *consumed, kx_error *err);
/* Moves the completed frame out and resets the decoder for the next frame. */
void kx_decoder_take(kx_decoder *d, kx_frame *out);
/* In the PAYLOAD state, where the next bytes belong, so a reader can fill the payload
 * directly (no copy); returns 0 and leaves *ptr NULL otherwise. */
size_t kx_decoder_direct(kx_decoder *d, uint8_t **ptr);
/* After writing n (<= what kx_decoder_direct returned) bytes there directly.
 * Returns 1 when that completed the frame, else 0. */
int kx_decoder_advance(kx_decoder *d, size_t n);
/* True when the decoder holds part of a frame (for idle/shutdown decisions). */
int kx_decoder_partial(const kx_decoder *d);

/* Header-first mode (the daemon), so nothing is allocated for a payload before its header
 * has been judged: kx_decoder_feed then returns 2 once a frame's header is complete (and
 * again, consuming nothing, until the caller decides). d->cur.header (NUL-terminated),
 * header_len and payload_len are valid then. The caller either accepts the payload
 * (kx_decoder_accept: allocated, read as usual, the frame taken on 1) or discards it
 * (kx_decoder_discard: its bytes are consumed into nothing, the header is freed, and the
 * frame ends without a take; feed stops at its end as at any frame's end). */
void kx_decoder_header_first(kx_decoder *d);
/* In KX_DEC_HEADER_READY: allocates the first `keep` payload bytes (at most payload_len;
 * the bytes past them, which the caller knows no array uses, are consumed and dropped) and
 * reads on. The frame then taken has payload_len == keep. Returns 0, or -1 with *err set
 * (internal, out of memory) and the decoder still HEADER_READY, so the caller can discard
 * instead. */
int kx_decoder_accept(kx_decoder *d, uint64_t keep, kx_error *err);
/* In KX_DEC_HEADER_READY: drop this frame's payload (state DISCARD, or the next frame's
 * PREFIX when it is empty). */
void kx_decoder_discard(kx_decoder *d);
/* Bytes of the current frame received so far (prefix, header and payload). */
uint64_t kx_decoder_frame_bytes(const kx_decoder *d);

/* ---- replies --------------------------------------------------------- */

/* Encodes a complete reply frame (prefix + JSON, payload_len 0) into a malloc'd buffer.
 * json is the reply object text. Returns 0 or -1 (out of memory). */
int kx_reply_frame(const char *json, size_t json_len, uint8_t **out, size_t *out_len);
/* {"id": id (omitted when NULL), "ok": false, "error": {"code", "message"}} as a frame. */
int kx_reply_error_frame(const char *id, const kx_error *err, uint8_t **out, size_t *out_len);
/* Building a reply with cJSON. kx_reply_begin makes {"id": id (omitted when NULL), "ok"}
 * (NULL when out of memory); the caller adds its keys, checking every cJSON_Add* result,
 * and passes the object to kx_reply_end, or NULL (after cJSON_Delete) when an add failed.
 * kx_reply_end prints it unformatted, frames it into a malloc'd *out and deletes it.
 * Returns 0, or -1 with *out NULL when obj is NULL or printing or framing failed: a reply
 * never goes out with a key missing. */
struct cJSON;
struct cJSON *kx_reply_begin(const char *id, int ok);
int kx_reply_end(struct cJSON *obj, uint8_t **out, size_t *out_len);

#endif
