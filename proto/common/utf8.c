/* Strict UTF-8 decoding rules, see utf8.h. */
#include "common/utf8.h"

size_t kx_utf8_seq_len(const uint8_t *s, size_t n) {
  if (n == 0)
    return 0;
  uint8_t c = s[0];
  if (c < 0x80)
    return 1;
  size_t len;
  uint8_t lo = 0x80, hi = 0xBF; /* the allowed range of the second byte */
  if (c >= 0xC2 && c <= 0xDF) {
    len = 2; /* 0xC0, 0xC1 would be overlong */
  } else if (c >= 0xE0 && c <= 0xEF) {
    len = 3;
    if (c == 0xE0)
      lo = 0xA0; /* overlong below U+0800 */
    else if (c == 0xED)
      hi = 0x9F; /* surrogates */
  } else if (c >= 0xF0 && c <= 0xF4) {
    len = 4;
    if (c == 0xF0)
      lo = 0x90; /* overlong below U+10000 */
    else if (c == 0xF4)
      hi = 0x8F; /* above U+10FFFF */
  } else {
    return 0;
  }
  if (n < len || s[1] < lo || s[1] > hi)
    return 0;
  for (size_t i = 2; i < len; i++)
    if ((s[i] & 0xC0) != 0x80)
      return 0;
  return len;
}

size_t kx_utf8_check(const uint8_t *s, size_t n) {
  size_t i = 0;
  while (i < n) {
    if (s[i] < 0x80) { /* ASCII runs are the common case */
      i++;
      continue;
    }
    size_t k = kx_utf8_seq_len(s + i, n - i);
    if (k == 0)
      return i;
    i += k;
  }
  return n;
}

void kx_utf8_sanitize(char *s, size_t n) {
  uint8_t *p = (uint8_t *)s;
  size_t i = 0;
  while (i < n) {
    size_t k = kx_utf8_seq_len(p + i, n - i);
    if (k == 0) {
      p[i] = '?';
      k = 1;
    }
    i += k;
  }
}
