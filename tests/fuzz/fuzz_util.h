/* Shared by the libFuzzer targets of the protocol and the request parser (kxservice): an
 * independent strict UTF-8 checker used as an oracle on every reply, and a reply-frame
 * check, besides fuzz_check.h. Header-only: each target is one translation unit. */
#ifndef KX_FUZZ_UTIL_H
#define KX_FUZZ_UTIL_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cJSON.h>

#include "fuzz_check.h"
#include "kxp.h"
#include "request.h"

/* RFC 3629 by table (written apart from daemon/request_strings.c's checker on purpose): no overlong
 * forms, no surrogates, nothing above U+10FFFF. */
static inline int fuzz_utf8_valid(const uint8_t *s, size_t n) {
  size_t i = 0;
  while (i < n) {
    uint8_t c = s[i];
    size_t len;
    uint8_t lo = 0x80, hi = 0xBF;
    if (c < 0x80) {
      i++;
      continue;
    } else if (c >= 0xC2 && c <= 0xDF) {
      len = 2;
    } else if (c >= 0xE0 && c <= 0xEF) {
      len = 3;
      if (c == 0xE0)
        lo = 0xA0;
      if (c == 0xED)
        hi = 0x9F;
    } else if (c >= 0xF0 && c <= 0xF4) {
      len = 4;
      if (c == 0xF0)
        lo = 0x90;
      if (c == 0xF4)
        hi = 0x8F;
    } else {
      return 0;
    }
    if (n - i < len)
      return 0;
    if (s[i + 1] < lo || s[i + 1] > hi)
      return 0;
    for (size_t k = 2; k < len; k++)
      if (s[i + k] < 0x80 || s[i + k] > 0xBF)
        return 0;
    i += len;
  }
  return 1;
}

/* A reply frame must decode as one frame without payload whose header is UTF-8 JSON with
 * "ok", the id echoed exactly, and for errors a known code. Frees buf. */
static inline void fuzz_check_reply(uint8_t *buf, size_t len, const char *id, int ok,
                                    const kx_error *err) {
  FUZZ_CHECK(buf != NULL && len > KXP_PREFIX_LEN);
  kx_decoder d;
  kx_decoder_init(&d, UINT32_MAX - 1, 0);
  size_t used = 0;
  kx_error derr;
  FUZZ_CHECK(kx_decoder_feed(&d, buf, len, &used, &derr) == 1);
  FUZZ_CHECK(used == len);
  kx_frame f;
  kx_decoder_take(&d, &f);
  FUZZ_CHECK(f.payload_len == 0);
  FUZZ_CHECK(fuzz_utf8_valid((const uint8_t *)f.header, f.header_len));
  cJSON *root = cJSON_ParseWithLength(f.header, f.header_len);
  FUZZ_CHECK(root != NULL && cJSON_IsObject(root));
  const cJSON *jok = cJSON_GetObjectItemCaseSensitive(root, "ok");
  FUZZ_CHECK(cJSON_IsBool(jok) && cJSON_IsTrue(jok) == (ok != 0));
  const cJSON *jid = cJSON_GetObjectItemCaseSensitive(root, "id");
  if (id == NULL) {
    FUZZ_CHECK(jid == NULL);
  } else {
    FUZZ_CHECK(cJSON_IsString(jid) && strcmp(jid->valuestring, id) == 0);
  }
  if (err != NULL) {
    const cJSON *e = cJSON_GetObjectItemCaseSensitive(root, "error");
    const cJSON *code = cJSON_GetObjectItemCaseSensitive(e, "code");
    const cJSON *msg = cJSON_GetObjectItemCaseSensitive(e, "message");
    FUZZ_CHECK(cJSON_IsString(code) && kx_code_from_name(code->valuestring) == err->code);
    FUZZ_CHECK(cJSON_IsString(msg) && strcmp(msg->valuestring, err->message) == 0);
  }
  cJSON_Delete(root);
  kx_frame_free(&f);
  free(buf);
}

/* The error reply the daemon would send for err (the id only when the request had one).
 * KX_FUZZ_VERBOSE=1 prints each one, to see what a seed or regression input reaches. */
static inline void fuzz_error_reply(const kx_request *req, const kx_error *err) {
  fuzz_check_error(err);
  if (getenv("KX_FUZZ_VERBOSE") != NULL)
    fprintf(stderr, "  -> %s: %s\n", kx_code_name(err->code), err->message);
  const char *id = (req != NULL && req->has_id) ? req->id : NULL;
  uint8_t *buf = NULL;
  size_t len = 0;
  FUZZ_CHECK(kx_reply_error_frame(id, err, &buf, &len) == 0);
  fuzz_check_reply(buf, len, id, 0, err);
}

#endif
