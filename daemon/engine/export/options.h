/* Format options: each option is one descriptor (option_table.c), each row of the format
 * table names the options it reads (formats.c), and this module validates any of them
 * generically, so a new option is one table line plus its documentation. A request carries one set of values for every option of the
 * table; an option shared by several formats (compress) has one value for all of them. */
#ifndef KX_EXPORT_OPTIONS_H
#define KX_EXPORT_OPTIONS_H

#include <stddef.h>

#include "common/kx_error.h"

#define KX_MAX_OPTIONS 16     /* distinct options over the whole table */
#define KX_OPT_FLOATS_MAX 300 /* values of all float-list options of one set together */

typedef enum kx_opt_type {
  KX_OPT_BOOL,   /* true or false */
  KX_OPT_CHOICE, /* one string of `choices` */
  KX_OPT_FLOATS, /* 1..max_count finite float32 values */
  KX_OPT_RATE,   /* a frame rate in Hz within [KX_FPS_MIN, KX_FPS_MAX] (common/kx_rates.h) */
} kx_opt_type;

typedef struct kx_option_desc {
  const char *name; /* the request key; the CLI flag is --name with '-' for '_' */
  kx_opt_type type;
  int def;                    /* BOOL: 0/1; CHOICE: index into choices; RATE: Hz */
  const char *const *choices; /* CHOICE: NULL-terminated */
  int max_count;              /* FLOATS */
  const char *doc;            /* one line: what it does, and the default when there is none */
} kx_option_desc;

typedef struct kx_option_value {
  int set; /* given by the request */
  int i;   /* BOOL, CHOICE */
  int n;   /* FLOATS: how many, from floats[off] */
  int off;
  double x; /* RATE */
} kx_option_value;

typedef struct kx_option_set {
  kx_option_value v[KX_MAX_OPTIONS]; /* indexed like kx_option_at */
  int n_floats;
  float floats[KX_OPT_FLOATS_MAX];
} kx_option_set;

/* Every format option, in the option table's order. */
int kx_option_count(void);
const kx_option_desc *kx_option_at(int i); /* NULL past the end */
/* Index of the option of that name, -1 when the table has none. */
int kx_option_index(const char *name);

void kx_options_init(kx_option_set *s); /* nothing given: every option at its default */
/* Setting an option the table lacks is internal; a value outside the option's rule is
 * bad_request (bad_values for a float that is not a finite float32), named after the
 * option ("betas[3]: ..."). */
int kx_options_set_bool(kx_option_set *s, const char *name, int v, kx_error *err);
int kx_options_set_choice(kx_option_set *s, const char *name, const char *v, kx_error *err);
int kx_options_set_floats(kx_option_set *s, const char *name, const double *v, int n,
                          kx_error *err);
int kx_options_set_rate(kx_option_set *s, const char *name, double v, kx_error *err);
/* From command-line text: "true"/"false"/"1"/"0" for BOOL, the choice, comma-separated
 * numbers for FLOATS, a number for RATE. */
int kx_options_set_text(kx_option_set *s, const char *name, const char *text, kx_error *err);

/* Values as the exporters read them: given or default (a NULL set: every default). Asking for an option the table lacks
 * is a programming error and aborts. */
int kx_options_bool(const kx_option_set *s, const char *name);
int kx_options_choice(const kx_option_set *s, const char *name);
double kx_options_rate(const kx_option_set *s, const char *name);
/* NULL (and *n 0) when not given. */
const float *kx_options_floats(const kx_option_set *s, const char *name, int *n);

/* "\"kimodo\" or \"exact\"": the choices as messages list them. */
void kx_option_choices_text(const kx_option_desc *d, char *buf, size_t cap);

#endif
