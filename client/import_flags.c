/* Import flags (import_flags.h): one table, parsed alike by convert and push --each. */
#include "import_flags.h"

#include <string.h>

typedef struct import_flag {
  const char *name;
  const char *choices; /* NULL: takes no value */
  const char *doc;
} import_flag;

enum { FLAG_BVH_REST, FLAG_CSV_XYZW, FLAG_CSV_REBUILD, FLAG_AMASS_Y_UP, N_FLAGS };

static const import_flag flags[N_FLAGS] = {
    [FLAG_BVH_REST] = {"bvh-input-rest", "auto|bones_seed|standard_tpose",
                       "an input BVH's rest pose (default auto: from its OFFSETs; --bvh-rest "
                       "is the rest pose BVHs are written in)"},
    [FLAG_CSV_XYZW] = {"csv-xyzw", NULL, "a CSV's root quaternion is x y z w"},
    [FLAG_CSV_REBUILD] = {"csv-rebuild", "hinge|kimodo",
                          "a CSV's hinge rotations: on the hinge, inverting --g1-projection "
                          "(default), or as Kimodo's reader builds them"},
    [FLAG_AMASS_Y_UP] = {"amass-y-up", NULL, "an AMASS file is already y-up"},
};


/* The index of value among "a|b|c", -1 when it is not one of them. */
static int choice_index(const char *choices, const char *value) {
  size_t n = strlen(value);
  int i = 0;
  for (const char *p = choices; *p; i++) {
    const char *e = strchr(p, '|');
    size_t len = e ? (size_t)(e - p) : strlen(p);
    if (len == n && strncmp(p, value, n) == 0)
      return i;
    if (!e)
      break;
    p = e + 1;
  }
  return -1;
}

int kx_import_flag_set(kx_import_options *io, int k, const char *value, kx_error *err) {
  if (k < 0 || k >= N_FLAGS)
    return kx_fail(err, KX_E_BAD_REQUEST, "no such import flag");
  const import_flag *f = &flags[k];
  int c = 0;
  if (f->choices && (value == NULL || (c = choice_index(f->choices, value)) < 0))
    return kx_fail(err, KX_E_BAD_REQUEST, "--%s: expected %s", f->name, f->choices);
  switch (k) {
  case FLAG_BVH_REST:
    io->bvh_rest = c == 0 ? KX_BVH_REST_AUTO : c == 1 ? KX_BVH_REST_BONES : KX_BVH_REST_STANDARD;
    break;
  case FLAG_CSV_XYZW:
    io->csv_xyzw = 1;
    break;
  case FLAG_CSV_REBUILD:
    io->csv_rebuild = c == 0 ? KX_CSV_REBUILD_HINGE : KX_CSV_REBUILD_KIMODO;
    break;
  case FLAG_AMASS_Y_UP:
    io->amass_y_up = 1;
    break;
  }
  return 0;
}

int kx_import_flags_longopts(struct option *out, int cap, int base) {
  int n = 0;
  for (int k = 0; k < N_FLAGS && n < cap; k++)
    out[n++] = (struct option){flags[k].name, flags[k].choices ? required_argument : no_argument,
                               NULL, base + k};
  return n;
}

void kx_import_flags_usage(FILE *f) {
  for (int k = 0; k < N_FLAGS; k++)
    fprintf(f, "  --%s%s%s\n        %s\n", flags[k].name, flags[k].choices ? " " : "",
            flags[k].choices ? flags[k].choices : "", flags[k].doc);
}
