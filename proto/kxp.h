/* KXP1 wire protocol: frames, typed requests, error codes, replies.
 * Shared by the daemon and the client; knows nothing about sockets or formats. */
#ifndef KXP_H
#define KXP_H

#include <stddef.h>
#include <stdint.h>

#define KXP_MAGIC "KXP1"
#define KXP_PREFIX_LEN 16
#define KXP_VERSION "0.1.0"

/* ---- errors ---------------------------------------------------------- */

typedef enum kx_code {
  KX_OK = 0,
  KX_E_BAD_FRAME,
  KX_E_TOO_LARGE,
  KX_E_BAD_JSON,
  KX_E_BAD_REQUEST,
  KX_E_UNKNOWN_OP,
  KX_E_UNKNOWN_SKELETON,
  KX_E_BAD_SHAPE,
  KX_E_BAD_DTYPE,
  KX_E_BAD_VALUES,
  KX_E_UNSUPPORTED_FORMAT,
  KX_E_BAD_PATH,
  KX_E_EXISTS,
  KX_E_IO_ERROR,
  KX_E_UNAUTHORIZED,
  KX_E_BUSY,
  KX_E_SHUTTING_DOWN,
  KX_E_INTERNAL,
  KX_CODE_COUNT
} kx_code;

typedef struct kx_error {
  kx_code code;
  char message[384];
} kx_error;

/* Sets *err (when not NULL) and returns -1, so callers can `return kx_fail(...)`. */
int kx_fail(kx_error *err, kx_code code, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
void kx_error_clear(kx_error *err);
/* "bad_shape", ...; "internal" for out-of-range values. */
const char *kx_code_name(kx_code code);
/* Reverse lookup; returns KX_CODE_COUNT when unknown. */
kx_code kx_code_from_name(const char *name);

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
void kx_frame_prefix_encode(uint8_t out[KXP_PREFIX_LEN], uint32_t header_len,
                            uint64_t payload_len);

typedef enum {
  KX_DEC_PREFIX, KX_DEC_HEADER, KX_DEC_PAYLOAD, KX_DEC_DONE, KX_DEC_FAILED,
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
int kx_decoder_feed(kx_decoder *d, const uint8_t *buf, size_t len, size_t *consumed,
                    kx_error *err);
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

/* ---- requests -------------------------------------------------------- */

typedef enum kx_op { KX_OP_EXPORT, KX_OP_PING, KX_OP_STATS } kx_op;

typedef enum kx_skel_id {
  KX_SKEL_SOMA30,
  KX_SKEL_SOMA77,
  KX_SKEL_G1SKEL34,
  KX_SKEL_SMPLX22,
  KX_SKEL_COUNT
} kx_skel_id;

typedef enum kx_dtype { KX_DT_F4, KX_DT_F8, KX_DT_B1, KX_DT_U1 } kx_dtype;

#define KX_MAX_DIMS 8
#define KX_MAX_ARRAYS 32
#define KX_NAME_MAX 64
#define KX_MAX_FORMATS 8
#define KX_FORMAT_NAME_MAX 16
#define KX_ID_MAX 256
#define KX_STEM_MAX 1024
#define KX_TOKEN_MAX 512
#define KX_MAX_BETAS 300

typedef struct kx_array_desc {
  char name[KX_NAME_MAX];
  kx_dtype dtype;
  int ndim;
  uint64_t shape[KX_MAX_DIMS];
  uint64_t offset; /* into the payload */
  uint64_t nbytes; /* itemsize * prod(shape), checked against the payload */
} kx_array_desc;

typedef struct kx_request {
  kx_op op;
  int has_id;
  char id[KX_ID_MAX];
  int has_token;
  char token[KX_TOKEN_MAX];

  /* export only (valid when op == KX_OP_EXPORT) */
  kx_skel_id skeleton; /* input skeleton, resolved from skeleton/model + joint count */
  double fps;          /* default 30 */
  char output[KX_STEM_MAX];
  int formats_given;   /* 0: defaults apply */
  int n_formats;
  char formats[KX_MAX_FORMATS][KX_FORMAT_NAME_MAX]; /* names as sent, deduplicated */
  int overwrite;
  int compress;

  int batched;  /* shapes were [B,T,...] */
  uint32_t B;   /* 1 when not batched */
  uint32_t T;
  uint32_t J;   /* input joint count */
  int n_arrays;
  kx_array_desc arrays[KX_MAX_ARRAYS];

  /* format options (later issues; parsed here so every client sees one contract) */
  int g1_projection_exact; /* "g1_projection": "kimodo" (default) | "exact" */
  int csv_header;          /* "csv_header": bool */
  int amass_z_up;          /* "amass_z_up": bool, default 1 */
  int n_betas;             /* 0: skeleton default */
  float betas[KX_MAX_BETAS];
} kx_request;

/* Parses and validates a JSON header against the payload length.
 * Every failure names the field. On success every array lies inside the payload,
 * no two overlap, and shapes/dtypes match the skeleton. */
int kx_request_parse(const char *json, size_t json_len, uint64_t payload_len,
                     kx_request *req, kx_error *err);
/* Finds a parsed array by name, NULL when absent. */
const kx_array_desc *kx_request_array(const kx_request *req, const char *name);
/* "somaskel30", ...; NULL for out-of-range. */
const char *kx_skel_name(kx_skel_id id);
/* Joint count fixed by the protocol for each skeleton. */
int kx_skel_joints(kx_skel_id id);
size_t kx_dtype_size(kx_dtype dt);
const char *kx_dtype_name(kx_dtype dt); /* "<f4", ... */

/* The arrays the protocol knows, with their trailing shape after [B,]T. Any other name is
 * passed through to the Kimodo NPZ. */
typedef enum kx_array_kind {
  KX_ARRAY_ROTATION,   /* [T,J,3,3] rotation matrices, <f4/<f8 */
  KX_ARRAY_JOINTS,     /* [T,J,3] joint positions, <f4/<f8 */
  KX_ARRAY_FRAME,      /* [T,w] one float vector per frame, <f4/<f8 */
  KX_ARRAY_FRAME_BOOL, /* [T,w] booleans per frame, |b1/|u1 */
} kx_array_kind;
#define KX_KNOWN_J 0 /* in kx_known_array.rest: the skeleton's joint count */
typedef struct kx_known_array {
  const char *name;
  kx_array_kind kind;
  int per_joint; /* rest[0] is the joint count */
  int width;     /* values per frame (per joint when per_joint) */
  int nrest;     /* dimensions after [B,]T */
  int rest[3];
} kx_known_array;
/* The known array of that name, NULL for a pass-through name. */
const kx_known_array *kx_known_array_find(const char *name);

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
