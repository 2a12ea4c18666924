/* Adding to an error's message after the fact: the front ends word the way out of an error
 * the engine reports without one (an `exists` names its targets; the wire adds "send
 * overwrite: true", the CLI "give --overwrite"). Internal: not part of the installed API. */
#ifndef KX_COMMON_ERROR_TEXT_H
#define KX_COMMON_ERROR_TEXT_H

#include "common/kx_error.h"

/* Appends suffix to err's message, whole: when both do not fit, the message is cut first
 * (at a UTF-8 character boundary). */
void kx_error_append(kx_error *err, const char *suffix);

/* The way out of an `exists` failure for n existing targets: "; <how> to replace it" or
 * "... them". */
void kx_error_exists_hint(kx_error *err, const char *how, int n);

#endif
