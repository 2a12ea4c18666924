/* How store paths are checked piecewise and shown in messages. */
#include "store/path.h"

#include <stdio.h>
#include <string.h>

int kx_name_show_len(const char *s, size_t max) {
  size_t n = strlen(s);
  if (n <= max)
    return (int)n;
  n = max;
  while (n > 0 && ((unsigned char)s[n] & 0xC0) == 0x80) n--;
  return (int)n;
}

int kx_name_is_dot(const char *p, size_t n) {
  return (n == 1 && p[0] == '.') || (n == 2 && p[0] == '.' && p[1] == '.');
}

int kx_name_is_tmp(const char *p, size_t n) {
  size_t k = sizeof KX_TMP_PREFIX - 1;
  return n >= k && memcmp(p, KX_TMP_PREFIX, k) == 0;
}

void kx_name_shown(const char *rel, char *out, size_t cap) {
  if (cap == 0)
    return;
  size_t n = strlen(rel);
  if (n < cap || cap < 16) {
    snprintf(out, cap, "%.*s", kx_name_show_len(rel, cap - 1), rel);
    return;
  }
  /* head ... tail: the tail keeps the file name, the head where it is */
  size_t room = cap - 4, tail = room / 3;
  int head = kx_name_show_len(rel, room - tail);
  const char *t = rel + n - tail;
  while (*t && ((unsigned char)*t & 0xC0) == 0x80) t++;
  snprintf(out, cap, "%.*s...%s", head, rel, t);
}
