/* Tokens of the text importers (text.h). */
#include "import/text.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

void kx_text_init(kx_text *t, const char *s, size_t len) {
  t->p = s;
  t->end = s + len;
  t->line = 1;
}

static int is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n'; }

int kx_text_token(kx_text *t, char *tok, int *line, kx_error *err) {
  while (t->p < t->end && is_space(*t->p)) {
    if (*t->p == '\n')
      t->line++;
    t->p++;
  }
  if (t->p >= t->end)
    return 0;
  const char *s = t->p;
  while (t->p < t->end && !is_space(*t->p)) t->p++;
  size_t n = (size_t)(t->p - s);
  if (line)
    *line = t->line;
  if (n >= KX_TEXT_TOKEN_MAX)
    return kx_fail(err, KX_E_BAD_REQUEST, "line %d: a token of %zu bytes, at most %d", t->line, n,
                   KX_TEXT_TOKEN_MAX - 1);
  memcpy(tok, s, n);
  tok[n] = 0;
  return 1;
}

/* A plain decimal ("-12.345678", "3e-2") of at most 19 digits whose integer m is below 2^53
 * and whose power of ten is within 10^±22: m and 10^k are both exact doubles, so one
 * multiplication or division is the correctly rounded value, strtod's bits (Clinger's fast
 * path). 0 when the token is not such a number (strtod then decides). */
static int fast_decimal(const char *c, double *v) {
  static const double p10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                 1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
  const int neg = *c == '-';
  c += neg || *c == '+';
  uint64_t m = 0;
  int digits = 0, frac = 0, any = 0;
  for (; *c >= '0' && *c <= '9'; c++, any = 1)
    if ((m || *c != '0') && ++digits <= 19)
      m = m * 10 + (uint64_t)(*c - '0');
  if (*c == '.')
    for (c++; *c >= '0' && *c <= '9'; c++, any = 1, frac++)
      if ((m || *c != '0') && ++digits <= 19)
        m = m * 10 + (uint64_t)(*c - '0');
  if (!any || digits > 19)
    return 0;
  int k = -frac;
  if (*c == 'e' || *c == 'E') {
    const int eneg = c[1] == '-';
    c += 1 + (eneg || c[1] == '+');
    int e = 0, edig = 0;
    for (; *c >= '0' && *c <= '9' && edig < 4; c++, edig++) e = e * 10 + (*c - '0');
    if (edig == 0)
      return 0;
    k += eneg ? -e : e;
  }
  if (*c != 0 || m > (1ull << 53) || k < -22 || k > 22)
    return 0;
  const double d = k < 0 ? (double)m / p10[-k] : (double)m * p10[k];
  *v = neg ? -d : d;
  return 1;
}

int kx_text_number(const char *tok, double *v) {
  if (fast_decimal(tok, v))
    return 0;
  /* decimal only: strtod would also take hex ("0x96"), "inf" and "nan" */
  for (const char *c = tok; *c; c++)
    if (!((*c >= '0' && *c <= '9') || *c == '+' || *c == '-' || *c == '.' || *c == 'e' ||
          *c == 'E'))
      return -1;
  char *e;
  double d = strtod(tok, &e);
  if (e == tok || *e != 0 || !isfinite(d))
    return -1;
  *v = d;
  return 0;
}
