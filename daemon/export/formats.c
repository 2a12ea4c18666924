/* The export format table. One line group per format; an exporter's owner fills in its
 * export_fn (and defaults) when the exporter exists. */
#include <string.h>

#include "formats.h"

#define ALL_SKELETONS                                                                     \
  (KX_SKEL_BIT(KX_SKEL_SOMA30) | KX_SKEL_BIT(KX_SKEL_SOMA77) | KX_SKEL_BIT(KX_SKEL_G1SKEL34) | \
   KX_SKEL_BIT(KX_SKEL_SMPLX22))

static const kx_format_desc kx_formats[] = {
    /* name    skeletons                       defaults       export_fn  single  multi_prefix ext */
    {"npz", ALL_SKELETONS, ALL_SKELETONS, kx_export_npz, ".npz", NULL, ".npz"},
    {"bvh", KX_SKEL_SOMA_BITS, 0, kx_export_bvh, ".bvh", NULL, ".bvh"},
    {"csv", KX_SKEL_BIT(KX_SKEL_G1SKEL34), KX_SKEL_BIT(KX_SKEL_G1SKEL34), kx_export_qpos_csv, ".csv",
     NULL, ".csv"},
    {"amass", KX_SKEL_BIT(KX_SKEL_SMPLX22), KX_SKEL_BIT(KX_SKEL_SMPLX22), kx_export_amass,
     "_amass.npz", "amass_", ".npz"},
};

int kx_format_count(void) {
  return (int)(sizeof kx_formats / sizeof kx_formats[0]);
}

const kx_format_desc *kx_format_at(int i) {
  if (i < 0 || i >= kx_format_count())
    return NULL;
  return &kx_formats[i];
}

const kx_format_desc *kx_format_find(const char *name) {
  if (name == NULL)
    return NULL;
  for (int i = 0; i < kx_format_count(); i++)
    if (strcmp(kx_formats[i].name, name) == 0)
      return &kx_formats[i];
  return NULL;
}
