/* Reply frames: prefix + JSON header, payload_len 0. */
#include <stdlib.h>
#include <string.h>

#include <cJSON.h>

#include "kxp.h"

int kx_reply_frame(const char *json, size_t json_len, uint8_t **out, size_t *out_len) {
  *out = NULL;
  *out_len = 0;
  if (json_len == 0 || json_len > UINT32_MAX)
    return -1;
  uint8_t *buf = malloc(KXP_PREFIX_LEN + json_len);
  if (buf == NULL)
    return -1;
  kx_frame_prefix_encode(buf, (uint32_t)json_len, 0);
  memcpy(buf + KXP_PREFIX_LEN, json, json_len);
  *out = buf;
  *out_len = KXP_PREFIX_LEN + json_len;
  return 0;
}

int kx_reply_error_frame(const char *id, const kx_error *err, uint8_t **out, size_t *out_len) {
  *out = NULL;
  *out_len = 0;
  cJSON *root = cJSON_CreateObject();
  cJSON *e = NULL;
  int ok = root != NULL;
  if (ok && id != NULL)
    ok = cJSON_AddStringToObject(root, "id", id) != NULL;
  ok = ok && cJSON_AddFalseToObject(root, "ok") != NULL;
  ok = ok && (e = cJSON_AddObjectToObject(root, "error")) != NULL;
  ok = ok && cJSON_AddStringToObject(e, "code", kx_code_name(err->code)) != NULL;
  ok = ok && cJSON_AddStringToObject(e, "message", err->message) != NULL;
  char *text = ok ? cJSON_PrintUnformatted(root) : NULL;
  cJSON_Delete(root);
  if (text == NULL)
    return -1;
  int rc = kx_reply_frame(text, strlen(text), out, out_len);
  cJSON_free(text);
  return rc;
}
