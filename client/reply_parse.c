/* Replies: the reply object's text parsed into kx_reply's fields, and its accessors. */
#include "reply_parse.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cjson/cJSON.h>

/* kx_reply.doc is the parsed reply; the public header names it without cJSON. */
const cJSON *kxc_reply_doc(const kx_reply *r) { return (const cJSON *)(const void *)r->doc; }

static char *dup_str(const char *s) { return strdup(s ? s : ""); }

int kxc_reply_parse(char *json, size_t len, kx_reply *r, kx_error *err) {
  memset(r, 0, sizeof *r);
  r->samples = r->frames = -1;
  r->elapsed_ms = -1;
  r->json = json;
  r->json_len = len;
  cJSON *obj = cJSON_ParseWithLength(json, len);
  if (obj == NULL || !cJSON_IsObject(obj)) {
    cJSON_Delete(obj);
    kx_reply_free(r);
    return kx_fail(err, KX_E_BAD_FRAME, "reply: header is not a JSON object");
  }
  r->doc = (struct kx_reply_doc *)(void *)obj;
  r->ok = cJSON_IsTrue(cJSON_GetObjectItemCaseSensitive(obj, "ok"));
  const cJSON *id = cJSON_GetObjectItemCaseSensitive(obj, "id");
  if (cJSON_IsString(id) && (r->id = dup_str(id->valuestring)) == NULL)
    goto oom;
  r->code = KX_OK;
  const char *msg = "";
  if (!r->ok) {
    const cJSON *e = cJSON_GetObjectItemCaseSensitive(obj, "error");
    const cJSON *code = cJSON_GetObjectItemCaseSensitive(e, "code");
    const cJSON *m = cJSON_GetObjectItemCaseSensitive(e, "message");
    const char *name = cJSON_IsString(code) ? code->valuestring : "internal";
    snprintf(r->code_name, sizeof r->code_name, "%s", name);
    r->code = kx_code_from_name(name);
    if (r->code == KX_OK) /* "ok" as an error code makes no sense; keep it an error */
      r->code = KX_E_INTERNAL;
    if (cJSON_IsString(m))
      msg = m->valuestring;
    else if (!cJSON_IsObject(e))
      msg = "reply has ok=false but no error object";
  }
  if ((r->message = dup_str(msg)) == NULL)
    goto oom;
  const cJSON *paths = cJSON_GetObjectItemCaseSensitive(obj, "paths");
  if (cJSON_IsArray(paths)) {
    int n = cJSON_GetArraySize(paths);
    r->paths = calloc((size_t)n + 1, sizeof *r->paths);
    if (r->paths == NULL)
      goto oom;
    const cJSON *p;
    cJSON_ArrayForEach(p, paths) {
      if (!cJSON_IsString(p))
        continue;
      if ((r->paths[r->n_paths] = dup_str(p->valuestring)) == NULL)
        goto oom;
      r->n_paths++;
    }
  }
  const cJSON *v;
  if (cJSON_IsNumber(v = cJSON_GetObjectItemCaseSensitive(obj, "samples")))
    r->samples = (long)v->valuedouble;
  if (cJSON_IsNumber(v = cJSON_GetObjectItemCaseSensitive(obj, "frames")))
    r->frames = (long)v->valuedouble;
  if (cJSON_IsNumber(v = cJSON_GetObjectItemCaseSensitive(obj, "elapsed_ms")))
    r->elapsed_ms = v->valuedouble;
  return 0;
oom:
  kx_reply_free(r);
  return kx_fail(err, KX_E_INTERNAL, "client: out of memory");
}

void kx_reply_free(kx_reply *r) {
  if (r == NULL)
    return;
  for (int i = 0; i < r->n_paths; i++) free(r->paths[i]);
  free(r->paths);
  free(r->message);
  free(r->id);
  free(r->json);
  cJSON_Delete((cJSON *)(void *)r->doc);
  memset(r, 0, sizeof *r);
}

int kx_reply_error(const kx_reply *r, kx_error *err) {
  if (r->ok)
    return 0;
  if (r->code == KX_CODE_COUNT) /* a code newer than this build: keep its name visible */
    return kx_fail(err, KX_E_INTERNAL, "%s: %s", r->code_name, r->message ? r->message : "");
  return kx_fail(err, r->code, "%s", r->message ? r->message : "");
}

const char *kx_reply_string(const kx_reply *r, const char *key) {
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(kxc_reply_doc(r), key);
  return cJSON_IsString(v) ? v->valuestring : NULL;
}

int kx_reply_number(const kx_reply *r, const char *key, double *out) {
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(kxc_reply_doc(r), key);
  if (!cJSON_IsNumber(v))
    return -1;
  *out = v->valuedouble;
  return 0;
}
