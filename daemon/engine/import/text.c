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
static const char *digits_of(const char *c, const char *end, uint64_t *m) {
  for (; c < end; c++) {
    const unsigned d = (unsigned)(unsigned char)*c - '0';
    if (d > 9)
      break;
    *m = *m * 10 + d; /* wraps past 19 digits: such a number is left to strtod */
  }
  return c;
}

static int fast_decimal(const char *c, const char *end, const char **stop, double *v) {
  static const double p10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                 1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
  const int neg = c < end && *c == '-';
  c += neg || (c < end && *c == '+');
  uint64_t m = 0;
  const char *i0 = c;
  c = digits_of(c, end, &m);
  long nd = c - i0, frac = 0;
  if (c < end && *c == '.') {
    const char *f0 = ++c;
    c = digits_of(c, end, &m);
    frac = c - f0;
  }
  if (nd + frac == 0 || nd + frac > 19) /* no digit, or more than m holds */
    return 0;
  long k = -frac;
  if (c < end && (*c == 'e' || *c == 'E')) {
    const int eneg = c + 1 < end && c[1] == '-';
    c += 1 + (eneg || (c + 1 < end && c[1] == '+'));
    const char *e0 = c;
    long e = 0;
    for (; c < end && *c >= '0' && *c <= '9' && c - e0 < 4; c++) e = e * 10 + (*c - '0');
    if (c == e0)
      return 0;
    k += eneg ? -e : e;
  }
  *stop = c;
  if (m > (1ull << 53) || k < -22 || k > 22)
    return 0;
  const double d = k < 0 ? (double)m / p10[-k] : (double)m * p10[k];
  *v = neg ? -d : d;
  return 1;
}

int kx_text_number(const char *tok, double *v) {
  const char *end = tok + strlen(tok), *stop;
  if (fast_decimal(tok, end, &stop, v) && stop == end)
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

int kx_text_next_number(kx_text *t, char *tok, double *v, int *line, kx_error *err) {
  while (t->p < t->end && is_space(*t->p)) {
    if (*t->p == '\n')
      t->line++;
    t->p++;
  }
  const char *e;
  if (fast_decimal(t->p, t->end, &e, v) && (e == t->end || is_space(*e)) &&
      e - t->p < KX_TEXT_TOKEN_MAX) {
    t->p = e; /* read in place: no copy */
    if (line)
      *line = t->line;
    return 1;
  }
  const int r = kx_text_token(t, tok, line, err); /* as a token: its limits and messages */
  if (r <= 0)
    return r;
  return kx_text_number(tok, v) == 0 ? 1 : 2;
}
