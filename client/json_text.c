/* JSON text the library hands out or sends as the caller wrote it. */
#include "json_text.h"

#include <stdlib.h>
#include <string.h>

/* Copied into a malloc'd buffer because cJSON's allocator can be replaced process-wide
 * (cJSON_InitHooks in the caller's program), and callers free what we return with free(). */
char *kxc_json_print(const cJSON *j, int formatted) {
  char *text = formatted ? cJSON_Print(j) : cJSON_PrintUnformatted(j);
  if (text == NULL)
    return NULL;
  char *copy = strdup(text);
  cJSON_free(text);
  return copy;
}

int kxc_json_add_token(const char *header_json, const char *token, char **with_token,
                       kx_error *err) {
  *with_token = NULL;
  if (header_json == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST, "header: no header text given");
  cJSON *hdr = cJSON_ParseWithOpts(header_json, NULL, 1);
  if (hdr == NULL)
    return kx_fail(err, KX_E_BAD_JSON, "header: not valid JSON text");
  int is_obj = cJSON_IsObject(hdr);
  int has_token = cJSON_GetObjectItemCaseSensitive(hdr, "token") != NULL;
  int empty = hdr->child == NULL;
  cJSON_Delete(hdr);
  if (!is_obj)
    return kx_fail(err, KX_E_BAD_REQUEST, "header: must be a JSON object");
  if (token == NULL || has_token)
    return 0;
  /* The caller's bytes go out unchanged after the token: duplicate keys, number spellings
   * and key order are what a test of the daemon may be about. */
  cJSON *tok = cJSON_CreateString(token);
  char *quoted = tok != NULL ? cJSON_PrintUnformatted(tok) : NULL;
  cJSON_Delete(tok);
  const char *brace = strchr(header_json, '{'); /* an object's text starts with it */
  size_t qlen = quoted != NULL ? strlen(quoted) : 0;
  char *out = quoted != NULL ? malloc(strlen(header_json) + qlen + 16) : NULL;
  if (out != NULL) {
    char *p = out;
    memcpy(p, "{\"token\":", 9);
    p += 9;
    memcpy(p, quoted, qlen);
    p += qlen;
    if (!empty)
      *p++ = ',';
    strcpy(p, brace + 1);
  }
  cJSON_free(quoted);
  if (out == NULL)
    return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
  *with_token = out;
  return 0;
}
