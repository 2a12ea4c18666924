/* The request parser's leaf helpers, used by request.c and request_arrays.c alike (so
 * neither calls the other back): an array by name, and the no-key-twice rule. */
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
