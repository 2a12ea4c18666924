/* kx_jdoc over cJSON; see kx_jsondoc.h. */
#include <cjson/cJSON.h>
#include <math.h>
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

/* cJSON prints a number as "%1.15g" (then "%1.17g" when that does not read back): for an
 * integer of magnitude below 10^15 both are its decimal digits, so those are printed here
 * (without printf and the read-back) and added as raw text, the same bytes. */
static int int_text(double v, char *out) {
  if (!(fabs(v) < 1e15) || v != (double)(long long)v || (v == 0.0 && signbit(v)))
    return 0;
  long long n = (long long)v;
  char tmp[24];
  int k = 0;
  unsigned long long u = n < 0 ? 0ull - (unsigned long long)n : (unsigned long long)n;
  do {
    tmp[k++] = (char)('0' + u % 10);
    u /= 10;
  } while (u);
  int len = 0;
  if (n < 0)
    out[len++] = '-';
  while (k) out[len++] = tmp[--k];
  out[len] = '\0';
  return 1;
}

void kx_jdoc_number(kx_jdoc *d, kx_jval *parent, const char *key, double v) {
  char text[32];
  add(d, parent, key, int_text(v, text) ? cJSON_CreateRaw(text) : cJSON_CreateNumber(v));
}

void kx_jdoc_string(kx_jdoc *d, kx_jval *parent, const char *key, const char *v) {
  add(d, parent, key, cJSON_CreateString(v));
}

int kx_jdoc_size(const kx_jval *v) { return v ? cJSON_GetArraySize((const cJSON *)v) : 0; }

void kx_jdoc_raw(kx_jdoc *d, kx_jval *parent, const char *key, const char *json) {
  add(d, parent, key, cJSON_CreateRaw(json));
}

kx_jval *kx_jdoc_item(const kx_jval *array, int i) {
  return array ? (kx_jval *)cJSON_GetArrayItem((const cJSON *)array, i) : NULL;
}

char *kx_jdoc_print_value(const kx_jval *v) {
  return v ? cJSON_PrintUnformatted((const cJSON *)v) : NULL;
}

char *kx_jdoc_print(kx_jdoc *d) { return d->oom ? NULL : cJSON_PrintUnformatted(d->root); }

void kx_jdoc_free_text(char *text) { cJSON_free(text); }

void kx_jdoc_free(kx_jdoc *d) {
  if (!d)
    return;
  cJSON_Delete(d->root);
  free(d);
}
