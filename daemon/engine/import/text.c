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

int kx_text_number(const char *tok, double *v) {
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

/* Clinger's fast path: a decimal of at most 19 significant digits whose value is w · 10^e
 * with w <= 2^53 and |e| <= 22 is one IEEE multiplication or division of two exact doubles,
 * so correctly rounded: the double strtod gives. Anything else goes to strtod. */
static const double POW10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                 1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

static int is_digit(char c) { return c >= '0' && c <= '9'; }

static int slow_number(const char *s, size_t n, double *v) {
  char tok[KX_TEXT_TOKEN_MAX];
  if (n >= sizeof tok)
    return -1;
  memcpy(tok, s, n);
  tok[n] = 0;
  return kx_text_number(tok, v);
}

int kx_text_number_span(const char *s, size_t n, double *v) {
  const char *p = s, *e = s + n;
  const int neg = p < e && *p == '-';
  if (p < e && (*p == '+' || *p == '-'))
    p++;
  uint64_t w = 0;
  int sig = 0, digits = 0, scale = 0;
  for (; p < e && is_digit(*p); p++, digits++) {
    if (w == 0 && *p == '0')
      continue; /* a leading zero */
    if (sig++ < 19)
      w = w * 10 + (uint64_t)(*p - '0');
  }
  if (p < e && *p == '.')
    for (p++; p < e && is_digit(*p); p++, digits++) {
      if (w == 0 && *p == '0') {
        scale--;
        continue;
      }
      if (sig++ < 19)
        w = w * 10 + (uint64_t)(*p - '0'), scale--;
    }
  if (digits == 0)
    return -1;
  long ex = 0;
  if (p < e && (*p == 'e' || *p == 'E')) {
    p++;
    const int eneg = p < e && *p == '-';
    if (p < e && (*p == '+' || *p == '-'))
      p++;
    if (p == e || !is_digit(*p))
      return -1;
    for (; p < e && is_digit(*p); p++)
      if (ex < 100000)
        ex = ex * 10 + (*p - '0');
    if (eneg)
      ex = -ex;
  }
  if (p != e)
    return -1;
  if (w == 0) {
    *v = neg ? -0.0 : 0.0;
    return 0;
  }
  const long e10 = ex + scale;
  if (sig > 19 || w > (1ull << 53) || e10 < -22 || e10 > 22)
    return slow_number(s, n, v);
  const double d = e10 < 0 ? (double)w / POW10[-e10] : (double)w * POW10[e10];
  *v = neg ? -d : d;
  return 0;
}
