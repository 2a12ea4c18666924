/* Strict UTF-8 (RFC 3629): no overlong forms, no surrogates (U+D800..U+DFFF), nothing above
 * U+10FFFF. Used for the request header's strings and to keep error messages UTF-8. */
#ifndef KX_UTF8_H
#define KX_UTF8_H

#include <stddef.h>
#include <stdint.h>

/* Bytes of the well-formed sequence at s[0] (1 to 4; NUL counts as one), or 0 when
 * s[0..n) does not start with one (n == 0 included). */
size_t kx_utf8_seq_len(const uint8_t *s, size_t n);

/* Offset of the first byte not part of a well-formed sequence, n when all of s is UTF-8. */
size_t kx_utf8_check(const uint8_t *s, size_t n);

/* Replaces every byte not part of a well-formed sequence by '?' (in place, same length), so
 * text cut in the middle of a character, or holding a client's bytes, stays UTF-8. */
void kx_utf8_sanitize(char *s, size_t n);

#endif
