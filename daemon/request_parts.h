/* The parts of the request parser (request.c) kept in files of their own. */
#ifndef KX_REQUEST_PARTS_H
#define KX_REQUEST_PARTS_H

#include <stddef.h>
#include <stdint.h>

#include <cJSON.h>

#include "request.h"

#define KX_U53_MAX (UINT64_C(1) << 53) /* largest integer a JSON double holds exactly */

/* request_fields.c: fails with bad_request "<where><key>: given more than once" when obj holds one
 * of the keys twice (cJSON keeps duplicates and would silently use the first). */
/* Refuses (bad_request) the first key of obj that is not one of known, naming it, with the
 * nearest known key as a suggestion and all of them listed, nearest first. */
#define KX_REQUEST_MAX_KEYS 64
int kx_request_check_known(const cJSON *obj, const char *const *known, int nknown, kx_error *err);
int kx_request_check_unique(const cJSON *obj, const char *const *keys, int nkeys, const char *where,
                            kx_error *err);

/* request_strings.c: every string of the header text (keys included) is UTF-8 without
 * \u0000; the error names the key the string belongs to. */
int kx_request_check_strings(const char *s, size_t len, kx_error *err);

/* request_arrays.c: the "arrays" list into req->arrays; then the shapes (B, T and the joint
 * count agree, the skeleton resolved from the joint count when only a model was given);
 * then the layout (inside the payload, no two overlapping). */
int kx_request_parse_arrays(const cJSON *root, kx_request *req, kx_error *err);
int kx_request_check_shapes(kx_request *req, int have_skel, kx_error *err);
int kx_request_check_layout(const kx_request *req, uint64_t payload_len, kx_error *err);

#endif
