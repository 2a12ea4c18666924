#include "common/error_text.h"

#include <stdio.h>
#include <string.h>

void kx_error_append(kx_error *err, const char *suffix) {
  size_t cap = sizeof err->message, len = strlen(err->message), add = strlen(suffix);
  if (add >= cap)
    add = cap - 1;
  if (len + add >= cap) {
    len = cap - 1 - add;
    while (len > 0 && ((unsigned char)err->message[len] & 0xC0) == 0x80)
      len--; /* not inside a character */
  }
  memcpy(err->message + len, suffix, add);
  err->message[len + add] = '\0';
}

void kx_error_exists_hint(kx_error *err, const char *how, int n) {
  char s[128];
  snprintf(s, sizeof s, "; %s to replace %s", how, n > 1 ? "them" : "it");
  kx_error_append(err, s);
}
