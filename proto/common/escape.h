/* One rule for text that reaches a log or a terminal: what a terminal or a log viewer would
 * act on is written as an escape, \\xHH for C0 controls and DEL, \\uHHHH for C1 controls
 * and U+2028/2029 (line and paragraph separators), so a client's id, a stem or a file name
 * cannot forge a line or move a cursor. Everything else passes, UTF-8 included. */
#ifndef KX_COMMON_ESCAPE_H
#define KX_COMMON_ESCAPE_H

#include <stddef.h>

/* in, escaped, into out[cap] (cut at cap, always NUL-terminated). */
void kx_escape_controls(const char *in, char *out, size_t cap);

#endif
