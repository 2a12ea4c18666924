/* The export request's own options (PROTOCOL.md 4.2), as the format table holds the format
 * options (export/options.h): one row per option with its type, default, range and help.
 * The daemon's header parser, the CLI flags of push, push --each and convert, and
 * `kimodo-export --list-options` (which the documents' checks read) all come from this
 * table, so a new request option is one row, one field of kx_reqopts and its use. Plain
 * data: no JSON here. */
#ifndef KX_REQOPTS_H
#define KX_REQOPTS_H

#include <stddef.h>

#include "common/kx_error.h"

typedef enum kx_reqopt_type {
  KX_REQOPT_BOOL, /* true or false */
  KX_REQOPT_RATE, /* a frame rate in Hz: a number within [min, max] */
} kx_reqopt_type;

/* The CLI commands taking an option's flag: --NAME ('-' for '_'), a bool also --no-NAME. */
#define KX_REQOPT_PUSH 1u    /* push and push --each */
#define KX_REQOPT_CONVERT 2u /* convert, which does locally what the daemon does */

#define KX_REQOPT_MAX 16 /* rows the table may have */

/* The values, typed; `given` has bit i set when row i was given. */
typedef struct kx_reqopts {
  double fps;          /* the arrays' rate */
  double resample_fps; /* > 0: each sample resampled to this rate */
  int complete;        /* the derived fields the arrays lack are added */
  int overwrite;       /* existing targets are replaced */
  unsigned given;
} kx_reqopts;

typedef struct kx_reqopt_desc {
  const char *name; /* the request key */
  kx_reqopt_type type;
  size_t offset;   /* of the value in kx_reqopts: an int for BOOL, a double for RATE */
  double def;      /* BOOL: 0 or 1; RATE: the value, 0 for none */
  double min, max; /* RATE */
  unsigned fronts; /* KX_REQOPT_PUSH | KX_REQOPT_CONVERT */
  const char *arg; /* RATE: the flag's value in help texts ("HZ") */
  const char *help;
} kx_reqopt_desc;

int kx_reqopt_count(void);
const kx_reqopt_desc *kx_reqopt_at(int i); /* NULL past the end */
int kx_reqopt_index(const char *name);     /* -1 when the table has none */

void kx_reqopts_init(kx_reqopts *o); /* every option at its default, none given */
/* A value for row i; outside the row's rule is bad_request naming the option
 * ("fps: must be >= 0.001 and <= 1000, got 5000"). */
int kx_reqopt_set_bool(kx_reqopts *o, int i, int v, kx_error *err);
int kx_reqopt_set_number(kx_reqopts *o, int i, double v, kx_error *err);
/* From command-line text: "true"/"false"/"1"/"0", or a number. */
int kx_reqopt_set_text(kx_reqopts *o, int i, const char *text, kx_error *err);
int kx_reqopt_given(const kx_reqopts *o, int i);
int kx_reqopt_bool(const kx_reqopts *o, int i);
double kx_reqopt_number(const kx_reqopts *o, int i);

#endif
