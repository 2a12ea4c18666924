#include "common/escape.h"

#include <stdio.h>

void kx_escape_controls(const char *in, char *out, size_t cap) {
  if (cap == 0)
    return;
  size_t len = 0;
  for (const unsigned char *s = (const unsigned char *)in; *s != '\0' && len + 8 < cap; s++) {
    if (*s < 0x20 || *s == 0x7f) {
      len += (size_t)snprintf(out + len, cap - len, "\\x%02x", *s);
    } else if (*s == 0xc2 && s[1] >= 0x80 && s[1] <= 0x9f) {
      len += (size_t)snprintf(out + len, cap - len, "\\u%04x", s[1]);
      s++;
    } else if (*s == 0xe2 && s[1] == 0x80 && (s[2] == 0xa8 || s[2] == 0xa9)) {
      len += (size_t)snprintf(out + len, cap - len, "\\u%04x", 0x2000 + (s[2] - 0x80));
      s += 2;
    } else {
      out[len++] = (char)*s;
    }
  }
  out[len] = '\0';
}
