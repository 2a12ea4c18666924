/* A tokenizer over text in memory (not NUL-terminated), counting lines for messages. */
#ifndef KX_TEXT_H
#define KX_TEXT_H

#include <stddef.h>

#include "common/kx_error.h"

typedef struct kx_text {
  const char *p, *end;
  int line; /* 1-based line of p */
} kx_text;

#define KX_TEXT_TOKEN_MAX 128

void kx_text_init(kx_text *t, const char *s, size_t len);
/* The next whitespace-separated token into tok (NUL-terminated); 0 at the end of the text,
 * -1 with *err when longer than KX_TEXT_TOKEN_MAX - 1. *line gets its line. */
int kx_text_token(kx_text *t, char *tok, int *line, kx_error *err);
/* A finite number from a whole token; -1 when it is not one. */
int kx_text_number(const char *tok, double *v);
/* The same for the n bytes at s (not NUL-terminated, no spaces), without strtod for the
 * usual CSV numbers (up to 19 digits, exponents within ±22): the same double, correctly
 * rounded, some ten times faster. */
int kx_text_number_span(const char *s, size_t n, double *v);
/* The plain decimal that starts at s (sign, digits, point, exponent; no spaces), read as
 * kx_text_number_span reads it: the same double; returns where it ends, or NULL when s does
 * not start with one. Nothing at or past e is read. */
const char *kx_text_decimal(const char *s, const char *e, double *v);
/* Up to n kx_text_decimal fields, each ended by ',' or e: how many were read into v, and in
 * *next where the next field starts (NULL when the last one read ended at e). */
int kx_text_decimal_row(const char *s, const char *e, double *v, int n, const char **next);
/* The next token as a number: kx_text_token then kx_text_number, or read in place by
 * kx_text_number_span when it is a plain decimal. 1 with *v, 0 at the end, -1 with *err
 * for a token too long, 2 when it is not a number (then tok holds it). */
int kx_text_next_number(kx_text *t, char *tok, double *v, int *line, kx_error *err);

/* The next line of [*p, end) that is not blank (only spaces, tabs, CRs) into [*s, *e), *p
 * past it, *line counting every line: 1, or 0 at the end; -1 with *err for a line longer
 * than max bytes, blank or not. */
int kx_text_next_line(const char **p, const char *end, size_t max, int *line, const char **s,
                      const char **e, kx_error *err);

#endif
