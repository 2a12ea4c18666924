/* The format table and its options: generic validation (options.c), format resolution, and
 * the table checked against the documents and clients that restate it: PROTOCOL.md's
 * request table and the Python client's option list must name every option with its type
 * and default, so a new option cannot land in one place only. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>

#include "export/formats.h"
#include "export/options.h"
#include "testutil.h"

static char *read_text(const char *rel) {
  const char *src = getenv("KX_SOURCE");
  char path[512];
  snprintf(path, sizeof path, "%s/%s", src ? src : ".", rel);
  FILE *f = fopen(path, "rb");
  if (!f)
    fail_msg("%s: cannot open (KX_SOURCE=%s)", path, src ? src : "(unset)");
  fseek(f, 0, SEEK_END);
  long n = ftell(f);
  fseek(f, 0, SEEK_SET);
  char *buf = malloc((size_t)n + 1);
  assert_int_equal(fread(buf, 1, (size_t)n, f), (size_t)n);
  buf[n] = '\0';
  fclose(f);
  return buf;
}

/* PROTOCOL.md's table row for a key: "| `name` | type | default | rule |". */
static void protocol_row(const char *doc, const char *name, char *type, char *def, size_t cap) {
  char head[96];
  snprintf(head, sizeof head, "| `%s`", name);
  const char *p = strstr(doc, head);
  if (!p)
    fail_msg("PROTOCOL.md: no row for option %s in the request table", name);
  const char *cells[3];
  const char *q = strchr(p + 1, '|');
  for (int i = 0; i < 3 && q; i++) {
    cells[i] = q + 1;
    q = strchr(q + 1, '|');
  }
  if (!q)
    fail_msg("PROTOCOL.md: row for %s is cut short", name);
  char *outs[2] = {type, def};
  for (int i = 0; i < 2; i++) {
    const char *a = cells[i], *b = strchr(a, '|');
    while (*a == ' ') a++;
    size_t n = (size_t)(b - a);
    while (n > 0 && a[n - 1] == ' ') n--;
    if (n >= cap)
      n = cap - 1;
    memcpy(outs[i], a, n);
    outs[i][n] = '\0';
  }
}

static void test_protocol_lists_every_option(void **state) {
  (void)state;
  char *doc = read_text("proto/PROTOCOL.md");
  assert_true(kx_option_count() > 0);
  for (int i = 0; i < kx_option_count(); i++) {
    const kx_option_desc *d = kx_option_at(i);
    char type[64], def[64];
    protocol_row(doc, d->name, type, def, sizeof type);
    const char *want = d->type == KX_OPT_BOOL     ? "bool"
                       : d->type == KX_OPT_CHOICE ? "string"
                       : d->type == KX_OPT_RATE   ? "number"
                                                  : "array of numbers";
    if (strcmp(type, want) != 0)
      fail_msg("PROTOCOL.md: %s is '%s', the table says '%s'", d->name, type, want);
    if (d->type == KX_OPT_BOOL && strcmp(def, d->def ? "true" : "false") != 0)
      fail_msg("PROTOCOL.md: %s defaults to '%s', the table to %d", d->name, def, d->def);
    char rate[32];
    snprintf(rate, sizeof rate, "%d", d->def);
    if (d->type == KX_OPT_RATE && strcmp(def, rate) != 0)
      fail_msg("PROTOCOL.md: %s defaults to '%s', the table to %s", d->name, def, rate);
    if (d->type == KX_OPT_CHOICE) {
      char quoted[64];
      snprintf(quoted, sizeof quoted, "`\"%s\"`", d->choices[d->def]);
      if (strcmp(def, quoted) != 0)
        fail_msg("PROTOCOL.md: %s defaults to %s, the table to %s", d->name, def, quoted);
      for (int k = 0; d->choices[k]; k++) {
        char c[64];
        snprintf(c, sizeof c, "\"%s\"", d->choices[k]);
        if (!strstr(doc, c))
          fail_msg("PROTOCOL.md: %s's choice %s is not described", d->name, c);
      }
    }
    /* the no-key-twice rule lists the keys the protocol defines */
    char key[80];
    snprintf(key, sizeof key, "`%s`,", d->name);
    const char *rule = strstr(doc, "A key the protocol defines");
    assert_non_null(rule);
    const char *end = strstr(rule, "given twice");
    const char *at = strstr(rule, key);
    if (!at || at > end)
      fail_msg("PROTOCOL.md: %s missing from the no-key-twice list", d->name);
  }
  free(doc);
}

static void test_python_client_knows_every_option(void **state) {
  (void)state;
  char *py = read_text("client/python/src/kimodo_export/request.py");
  const char *opts = strstr(py, "\nOPTION_TYPES = {");
  assert_non_null(opts);
  const char *end = strchr(opts, '}');
  for (int i = 0; i < kx_option_count(); i++) {
    const char *name = kx_option_at(i)->name;
    char q[80];
    snprintf(q, sizeof q, "\"%s\":", name);
    const char *at = strstr(opts, q);
    /* compress is a keyword of its own in export() */
    if ((!at || at > end) && !(strcmp(name, "compress") == 0 && strstr(py, "compress=False")))
      fail_msg("client/python request.py: option %s is not in OPTION_TYPES", name);
  }
  free(py);
}

/* Every option a format row names is in the option table, which is what requests and
 * exporters index (an option only in a row could not be set). */
static void test_rows_name_table_options(void **state) {
  (void)state;
  for (int f = 0; f < kx_format_count(); f++) {
    const kx_format_desc *fd = kx_format_at(f);
    for (int k = 0; fd->options != NULL && fd->options[k] != NULL; k++) {
      int i = kx_option_index(fd->options[k]->name);
      assert_true(i >= 0);
      assert_ptr_equal(kx_option_at(i), fd->options[k]);
    }
  }
}

static void test_options_generic_rules(void **state) {
  (void)state;
  kx_option_set s;
  kx_options_init(&s);
  kx_error err;
  /* defaults */
  assert_int_equal(kx_options_bool(&s, "compress"), 0);
  assert_int_equal(kx_options_bool(&s, "amass_z_up"), 1);
  assert_int_equal(kx_options_bool(NULL, "amass_z_up"), 1);
  assert_int_equal(kx_options_choice(&s, "g1_projection"), 0);
  int n = -1;
  assert_null(kx_options_floats(&s, "betas", &n));
  assert_int_equal(n, 0);
  /* choices */
  assert_int_equal(kx_options_set_choice(&s, "g1_projection", "exact", &err), 0);
  assert_int_equal(kx_options_choice(&s, "g1_projection"), 1);
  assert_int_equal(kx_options_set_choice(&s, "g1_projection", "Exact\x01", &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  assert_string_equal(err.message,
                      "g1_projection: must be \"kimodo\" or \"exact\", got \"Exact?\"");
  /* floats: count, range, replacement */
  double v[301];
  for (int i = 0; i < 301; i++) v[i] = i * 0.5;
  assert_int_equal(kx_options_set_floats(&s, "betas", v, 301, &err), -1);
  assert_string_equal(err.message, "betas: must hold 1 to 300 numbers, got 301");
  assert_int_equal(kx_options_set_floats(&s, "betas", v, 0, &err), -1);
  v[2] = 1e39;
  assert_int_equal(kx_options_set_floats(&s, "betas", v, 3, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_VALUES);
  assert_string_equal(err.message, "betas[2]: 1e+39 is not a finite float32");
  v[2] = 1.0;
  assert_int_equal(kx_options_set_floats(&s, "betas", v, 300, &err), 0);
  assert_int_equal(kx_options_set_floats(&s, "betas", v + 1, 2, &err), 0); /* given again */
  const float *f = kx_options_floats(&s, "betas", &n);
  assert_int_equal(n, 2);
  assert_true(f[0] == 0.5f && f[1] == 1.0f);
  /* text, as the CLI gives it */
  assert_int_equal(kx_options_set_text(&s, "csv_header", "true", &err), 0);
  assert_int_equal(kx_options_bool(&s, "csv_header"), 1);
  assert_int_equal(kx_options_set_text(&s, "csv_header", "yes", &err), -1);
  assert_int_equal(kx_options_set_text(&s, "betas", "1,2.5,-3", &err), 0);
  f = kx_options_floats(&s, "betas", &n);
  assert_true(n == 3 && f[1] == 2.5f && f[2] == -3.0f);
  assert_int_equal(kx_options_set_text(&s, "betas", "1,,2", &err), -1);
  assert_string_equal(err.message, "betas[1]: must be a number");
  /* rates: the bounds of common/kx_rates.h, from JSON numbers or text */
  assert_true(kx_options_rate(&s, "tracker_fps") == 50.0);
  assert_int_equal(kx_options_set_rate(&s, "tracker_fps", 1000.5, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  assert_string_equal(err.message, "tracker_fps: must be >= 0.001 and <= 1000, got 1000.5");
  assert_int_equal(kx_options_set_rate(&s, "tracker_fps", NAN, &err), -1);
  assert_int_equal(kx_options_set_text(&s, "tracker_fps", "60x", &err), -1);
  assert_string_equal(err.message, "tracker_fps: must be a number, got \"60x\"");
  assert_true(kx_options_rate(&s, "tracker_fps") == 50.0); /* refused values change nothing */
  assert_int_equal(kx_options_set_text(&s, "tracker_fps", "29.97", &err), 0);
  assert_true(kx_options_rate(&s, "tracker_fps") == 29.97);
  assert_int_equal(kx_options_set_rate(&s, "betas", 30, &err), -1); /* not a rate */
  assert_int_equal(err.code, KX_E_INTERNAL);
  assert_int_equal(kx_options_set_text(&s, "no_such_option", "1", &err), -1);
  /* a wrong type is the caller's bug */
  assert_int_equal(kx_options_set_bool(&s, "betas", 1, &err), -1);
  assert_int_equal(err.code, KX_E_INTERNAL);
  /* every distinct option once, findable by name */
  for (int i = 0; i < kx_option_count(); i++)
    assert_int_equal(kx_option_index(kx_option_at(i)->name), i);
  assert_int_equal(kx_option_index("nope"), -1);
  assert_null(kx_option_at(kx_option_count()));
}

static void test_formats_resolve(void **state) {
  (void)state;
  const kx_format_desc *out[KX_MAX_FORMATS];
  int n;
  kx_error err;
  const char *asked[] = {"bvh", "npz"};
  assert_int_equal(kx_formats_resolve(KX_SKEL_SOMA30, 1, asked, 2, out, &n, &err), 0);
  assert_int_equal(n, 2);
  assert_string_equal(out[0]->name, "npz"); /* table order */
  assert_string_equal(out[1]->name, "bvh");
  assert_int_equal(kx_formats_resolve(KX_SKEL_G1SKEL34, 1, asked, 2, out, &n, &err), -1);
  assert_int_equal(err.code, KX_E_UNSUPPORTED_FORMAT);
  assert_string_equal(err.message, "formats: 'bvh' is not supported for g1skel34 (g1skel34 "
                                   "supports npz, csv, glb, fbx, tracker)");
  const char *unknown[] = {"npz", "obj"};
  assert_int_equal(kx_formats_resolve(KX_SKEL_SOMA30, 1, unknown, 2, out, &n, &err), -1);
  assert_string_equal(
      err.message, "formats: 'obj' is not a known format (somaskel30 supports npz, bvh, glb, fbx)");
  const char *upper[] = {"NPZ"};
  assert_int_equal(kx_formats_resolve(KX_SKEL_SMPLX22, 1, upper, 1, out, &n, &err), -1);
  assert_string_equal(err.message, "formats: 'NPZ' is not a known format; names are lower case: "
                                   "'npz'? (smplx22 supports npz, amass, glb, fbx)");
  assert_int_equal(kx_formats_resolve(KX_SKEL_G1SKEL34, 0, NULL, 0, out, &n, &err), 0);
  assert_int_equal(n, 2); /* npz and csv, as Kimodo's CLI */
  /* every row's options are in the distinct list */
  for (int i = 0; i < kx_format_count(); i++) {
    const kx_format_desc *d = kx_format_at(i);
    for (int k = 0; d->options && d->options[k]; k++)
      assert_true(kx_option_at(kx_option_index(d->options[k]->name)) == d->options[k]);
  }
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_rows_name_table_options),
      cmocka_unit_test(test_options_generic_rules),
      cmocka_unit_test(test_formats_resolve),
      cmocka_unit_test(test_protocol_lists_every_option),
      cmocka_unit_test(test_python_client_knows_every_option),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
