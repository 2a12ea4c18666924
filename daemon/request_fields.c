/* The request parser's leaf helpers, used by request.c and request_arrays.c alike (so
 * neither calls the other back): an array by name, the no-key-twice rule, and unknown keys
 * refused with the known ones listed, nearest first. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "request_parts.h"

const kx_array_desc *kx_request_array(const kx_request *req, const char *name) {
  for (int i = 0; i < req->n_arrays; i++)
    if (strcmp(req->arrays[i].name, name) == 0)
      return &req->arrays[i];
  return NULL;
}

int kx_request_check_unique(const cJSON *obj, const char *const *keys, int nkeys, const char *where,
                            kx_error *err) {
  for (int k = 0; k < nkeys; k++) {
    int seen = 0;
    for (const cJSON *c = obj->child; c != NULL; c = c->next)
      if (c->string != NULL && strcmp(c->string, keys[k]) == 0 && ++seen > 1)
        return kx_fail(err, KX_E_BAD_REQUEST, "%s%s: given more than once", where, keys[k]);
  }
  return 0;
}

/* Edit distance (insert, delete, substitute, swap of neighbours), for "did you mean". */
static int distance(const char *a, const char *b) {
  size_t n = strlen(a), m = strlen(b);
  if (n > 64 || m > 64)
    return 99;
  int d[65][65];
  for (size_t i = 0; i <= n; i++) d[i][0] = (int)i;
  for (size_t j = 0; j <= m; j++) d[0][j] = (int)j;
  for (size_t i = 1; i <= n; i++)
    for (size_t j = 1; j <= m; j++) {
      int best = d[i - 1][j - 1] + (a[i - 1] != b[j - 1]);
      if (d[i - 1][j] + 1 < best)
        best = d[i - 1][j] + 1;
      if (d[i][j - 1] + 1 < best)
        best = d[i][j - 1] + 1;
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] &&
          d[i - 2][j - 2] + 1 < best)
        best = d[i - 2][j - 2] + 1;
      d[i][j] = best;
    }
  return d[n][m];
}

typedef struct ranked {
  const char *key;
  int d;
} ranked;

static int by_distance(const void *x, const void *y) {
  const ranked *a = x, *b = y;
  return a->d != b->d ? a->d - b->d : strcmp(a->key, b->key);
}

int kx_request_check_known(const cJSON *obj, const char *const *known, int nknown, kx_error *err) {
  for (const cJSON *c = obj->child; c != NULL; c = c->next) {
    int found = 0;
    for (int k = 0; k < nknown && !found; k++) found = strcmp(c->string, known[k]) == 0;
    if (found)
      continue;
    ranked r[KX_REQUEST_MAX_KEYS];
    int n = nknown < KX_REQUEST_MAX_KEYS ? nknown : KX_REQUEST_MAX_KEYS;
    for (int k = 0; k < n; k++) r[k] = (ranked){known[k], distance(c->string, known[k])};
    qsort(r, (size_t)n, sizeof r[0], by_distance);
    char list[320];
    size_t len = 0;
    list[0] = '\0';
    for (int k = 0; k < n && len + strlen(r[k].key) + 8 < sizeof list; k++)
      len += (size_t)snprintf(list + len, sizeof list - len, "%s%s", k ? ", " : "", r[k].key);
    const int close = n > 0 && r[0].d <= 2 + (int)strlen(r[0].key) / 4;
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: unknown key%s%s%s (known, nearest first: %s)",
                   kx_quote(c->string).s, close ? "; did you mean " : "", close ? r[0].key : "",
                   close ? "?" : "", list);
  }
  return 0;
}
