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

cJSON *kx_reply_begin(const char *id, int ok) {
  cJSON *o = cJSON_CreateObject();
  if (o == NULL)
    return NULL;
  if ((id != NULL && cJSON_AddStringToObject(o, "id", id) == NULL) ||
      cJSON_AddBoolToObject(o, "ok", ok) == NULL) {
    cJSON_Delete(o);
    return NULL;
  }
  return o;
}

int kx_reply_end(cJSON *obj, uint8_t **out, size_t *out_len) {
  *out = NULL;
  *out_len = 0;
  char *text = obj != NULL ? cJSON_PrintUnformatted(obj) : NULL;
  cJSON_Delete(obj);
  if (text == NULL)
    return -1;
  int rc = kx_reply_frame(text, strlen(text), out, out_len);
  cJSON_free(text);
  return rc;
}

int kx_reply_error_frame(const char *id, const kx_error *err, uint8_t **out, size_t *out_len) {
  cJSON *root = kx_reply_begin(id, 0);
  cJSON *e = root != NULL ? cJSON_AddObjectToObject(root, "error") : NULL;
  int ok = e != NULL && cJSON_AddStringToObject(e, "code", kx_code_name(err->code)) != NULL &&
           cJSON_AddStringToObject(e, "message", err->message) != NULL;
  if (!ok) {
    cJSON_Delete(root);
    root = NULL;
  }
  return kx_reply_end(root, out, out_len);
}
