/* Reading a reply object into kx_reply (client-internal). */
#ifndef KXC_REPLY_PARSE_H
#define KXC_REPLY_PARSE_H

#include <stddef.h>

#include <cjson/cJSON.h>

#include "kxclient.h"

/* Fills *r from the reply header json (malloc'd, NUL-terminated, len bytes), which *r then
 * owns, also on failure (freed then). Returns 0, or -1: bad_frame when it is not a JSON
 * object, internal when out of memory. */
int kxc_reply_parse(char *json, size_t len, kx_reply *r, kx_error *err);
/* The parsed reply object (NULL for a zeroed reply). */
const cJSON *kxc_reply_doc(const kx_reply *r);

#endif
