/* What a ping with "describe": true answers besides ok and the version: the formats this daemon writes and every
 * option a request may carry (the format options and the request's own), from the tables
 * the parser itself reads, so a client can ask before it sends. */
#ifndef KX_PING_H
#define KX_PING_H

#include <cjson/cJSON.h>
#include <stdint.h>

/* Adds "formats", "options", "request_options" and "limits" (the frame limits this
 * connection is held to, so a client can refuse an oversize file itself) to reply o.
 * Returns 0, -1 out of memory. */
int kx_ping_describe(cJSON *o, uint32_t max_header, uint64_t max_payload);

#endif
