/* The table of Kimodo's motion arrays; see arrays.h. */
#include "motion/arrays.h"

#include <string.h>

#define KX_J KX_KNOWN_J
static const kx_known_array kx_known[] = {
    {"posed_joints", KX_ARRAY_JOINTS, 1, 3, 2, {KX_J, 3}, 0},
    {"global_rot_mats", KX_ARRAY_ROTATION, 1, 9, 3, {KX_J, 3, 3}, 0},
    {"local_rot_mats", KX_ARRAY_ROTATION, 1, 9, 3, {KX_J, 3, 3}, 0},
    /* [T,6]: the newer Kimodo's SOMA output, toe ends beside the toe bases */
    {"foot_contacts", KX_ARRAY_FRAME_BOOL, 0, 4, 1, {4}, 6},
    {"smooth_root_pos", KX_ARRAY_FRAME, 0, 3, 1, {3}, 0},
    {"root_positions", KX_ARRAY_FRAME, 0, 3, 1, {3}, 0},
    {"global_root_heading", KX_ARRAY_FRAME, 0, 2, 1, {2}, 0},
};
#define KX_N_KNOWN ((int)(sizeof kx_known / sizeof kx_known[0]))

int kx_array_name_ok(const char *s) {
  size_t n = strlen(s);
  if (n == 0 || n >= KX_NAME_MAX)
    return 0;
  for (size_t i = 0; i < n; i++) {
    const char c = s[i]; /* ASCII only: isalnum would follow the locale */
    if (!((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
          c == '.' || c == '-'))
      return 0;
  }
  return 1;
}

const kx_known_array *kx_known_array_find(const char *name) {
  for (int i = 0; name != NULL && i < KX_N_KNOWN; i++)
    if (strcmp(kx_known[i].name, name) == 0)
      return &kx_known[i];
  return NULL;
}

int kx_known_array_width(const kx_known_array *k, uint64_t last) {
  if (last == (uint64_t)k->width)
    return k->width;
  return k->alt_width > 0 && last == (uint64_t)k->alt_width ? k->alt_width : 0;
}

_Static_assert(KX_NAME_MAX == 64, "KX_ARRAY_NAME_RULE says 63 characters");
