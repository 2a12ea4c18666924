/* kx_jdoc over cJSON; see kx_jsondoc.h. */
#include <cjson/cJSON.h>
#include <stdlib.h>

#include "common/kx_jsondoc.h"

struct kx_jdoc {
  cJSON *root;
  int oom;
};

kx_jdoc *kx_jdoc_new(void) {
  kx_jdoc *d = calloc(1, sizeof *d);
  if (d && !(d->root = cJSON_CreateObject())) {
    free(d);
    return NULL;
  }
  return d;
}

kx_jval *kx_jdoc_root(kx_jdoc *d) { return (kx_jval *)d->root; }

static cJSON *add(kx_jdoc *d, kx_jval *parent, const char *key, cJSON *item) {
  cJSON *p = (cJSON *)parent;
  if (item == NULL || p == NULL ||
      !(key ? cJSON_AddItemToObject(p, key, item) : cJSON_AddItemToArray(p, item))) {
    cJSON_Delete(item);
    d->oom = 1;
    return NULL;
  }
  return item;
}

kx_jval *kx_jdoc_object(kx_jdoc *d, kx_jval *parent, const char *key) {
  return (kx_jval *)add(d, parent, key, cJSON_CreateObject());
}

kx_jval *kx_jdoc_array(kx_jdoc *d, kx_jval *parent, const char *key) {
  return (kx_jval *)add(d, parent, key, cJSON_CreateArray());
}

void kx_jdoc_number(kx_jdoc *d, kx_jval *parent, const char *key, double v) {
  add(d, parent, key, cJSON_CreateNumber(v));
}

void kx_jdoc_string(kx_jdoc *d, kx_jval *parent, const char *key, const char *v) {
  add(d, parent, key, cJSON_CreateString(v));
}

int kx_jdoc_size(const kx_jval *v) { return v ? cJSON_GetArraySize((const cJSON *)v) : 0; }

char *kx_jdoc_print(kx_jdoc *d) { return d->oom ? NULL : cJSON_PrintUnformatted(d->root); }

void kx_jdoc_free_text(char *text) { cJSON_free(text); }

void kx_jdoc_free(kx_jdoc *d) {
  if (!d)
    return;
  cJSON_Delete(d->root);
  free(d);
}
