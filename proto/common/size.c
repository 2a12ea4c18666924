/* kx_parse_size (kx_size.h). */
#include "common/kx_size.h"

#include <ctype.h>
#include <errno.h>
#include <stdlib.h>

int kx_parse_size(const char *s, uint64_t lo, uint64_t hi, uint64_t *out) {
  char *end;
  errno = 0;
  if (!isdigit((unsigned char)*s)) /* strtoull would take a sign or blanks */
    return -1;
  uint64_t v = strtoull(s, &end, 10);
  if (errno != 0 || end == s)
    return -1;
  unsigned shift = 0;
  if (*end == 'K' || *end == 'k')
    shift = 10;
  else if (*end == 'M' || *end == 'm')
    shift = 20;
  else if (*end == 'G' || *end == 'g')
    shift = 30;
  if (shift != 0)
    end++;
  if (*end != '\0' || (shift != 0 && v > (UINT64_MAX >> shift)))
    return -1;
  v <<= shift;
  if (v < lo || v > hi)
    return -1;
  *out = v;
  return 0;
}
