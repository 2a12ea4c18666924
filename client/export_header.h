/* Building the export request header (client-internal). */
#ifndef KXC_EXPORT_HEADER_H
#define KXC_EXPORT_HEADER_H

#include <sys/uio.h>

#include <cjson/cJSON.h>

#include "kxclient.h"

/* The header object of an export (the caller cJSON_Deletes it), or NULL with *err set.
 * fallback_token is sent when opts has none. pieces (NULL when only the header is wanted)
 * gets each array's bytes, so the payload goes out with the sizes computed here. */
cJSON *kxc_build_export(const kx_client_array *arrays, int n_arrays, const kx_export_opts *opts,
                        const char *fallback_token, struct iovec *pieces, uint64_t *payload_len,
                        kx_error *err);

#endif
