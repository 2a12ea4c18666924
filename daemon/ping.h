/* What a ping with "describe": true answers besides ok and the version: the formats this daemon writes and every
 * option a request may carry (the format options and the request's own), from the tables
 * the parser itself reads, so a client can ask before it sends. */
#ifndef KX_PING_H
#define KX_PING_H

#include <cjson/cJSON.h>

/* Adds "formats", "options" and "request_options" to reply o. Returns 0, -1 out of memory. */
int kx_ping_describe(cJSON *o);

#endif
