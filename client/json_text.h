/* JSON text handed to the library's caller (client-internal). */
#ifndef KXC_JSON_TEXT_H
#define KXC_JSON_TEXT_H

#include <cjson/cJSON.h>

#include "common/kx_error.h"

/* j printed (formatted or not) into a malloc'd string, NULL when out of memory. */
char *kxc_json_print(const cJSON *j, int formatted);
/* Checks that header_json is the text of a JSON object; when token is not NULL and the
 * object has no "token" key, *with_token is a malloc'd copy with "token" put first, else
 * NULL (send the text as given). Returns 0, or -1 with *err set. */
int kxc_json_add_token(const char *header_json, const char *token, char **with_token,
                       kx_error *err);

#endif
