/* Tokens of the text importers (text.h). */
#include "import/text.h"

#include <math.h>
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
