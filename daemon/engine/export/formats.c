/* The export format table. One row per format; a row lists the options its exporter reads
 * (option_table.c), an option used by several formats is one descriptor in each row. */
#include <stdio.h>
#include <string.h>
#include <strings.h>

#include "export/formats.h"
#include "export/option_table.h"
#include "export/tracker.h"

#define ALL_SKELETONS                                                                          \
  (KX_SKEL_BIT(KX_SKEL_SOMA30) | KX_SKEL_BIT(KX_SKEL_SOMA77) | KX_SKEL_BIT(KX_SKEL_G1SKEL34) | \
   KX_SKEL_BIT(KX_SKEL_SMPLX22))

static const kx_option_desc *const npz_options[] = {&kx_opt_compress, NULL};
static const kx_option_desc *const bvh_options[] = {&kx_opt_bvh_rest, &kx_opt_bvh_euler, NULL};
static const kx_option_desc *const csv_options[] = {&kx_opt_g1_projection, &kx_opt_csv_header,
                                                    &kx_opt_csv_quat, &kx_opt_csv_layout, NULL};
static const kx_option_desc *const glb_options[] = {&kx_opt_glb_mesh, NULL};
static const kx_option_desc *const fbx_options[] = {&kx_opt_fbx_mesh, NULL};
static const kx_option_desc *const tracker_options[] = {&kx_opt_compress, &kx_opt_g1_projection,
                                                        &kx_opt_tracker_fps, NULL};
static const kx_option_desc *const amass_options[] = {&kx_opt_compress, &kx_opt_amass_z_up,
                                                      &kx_opt_betas, NULL};

static const kx_format_desc kx_formats[] = {
    /* name skeletons defaults export_fn single multi_prefix ext options work_per_frame
     * reads_derived own_rate angles_only reads_frames (npz, bvh and csv write from the motion through bounded
     * buffers: work_per_frame 0) */
    {"npz", ALL_SKELETONS, ALL_SKELETONS, kx_export_npz, ".npz", NULL, ".npz", npz_options, 0, 1, 0,
     0, 1},
    {"bvh", KX_SKEL_SOMA_BITS, 0, kx_export_bvh, ".bvh", NULL, ".bvh", bvh_options, 0, 0, 0, 0, 0},
    {"csv", KX_SKEL_BIT(KX_SKEL_G1SKEL34), KX_SKEL_BIT(KX_SKEL_G1SKEL34), kx_export_qpos_csv,
     ".csv", NULL, ".csv", csv_options, 0, 0, 0, 0, 1},
    /* AMASS's per-frame arrays: trans, root_orient, pose_body as float32 (3 + 3 + 63),
     * pose_jaw, pose_eye, pose_hand as float64 (3 + 6 + 90) */
    {"amass", KX_SKEL_BIT(KX_SKEL_SMPLX22), KX_SKEL_BIT(KX_SKEL_SMPLX22), kx_export_amass,
     "_amass.npz", "amass_", ".npz", amass_options, (3 + 3 + 63) * 4 + (3 + 6 + 90) * 8, 0, 0, 0,
     1},
    /* the BIN chunk is built whole: per frame a key time, a root translation and a rotation
     * per joint (at most somaskel77's 77) */
    {"glb", ALL_SKELETONS, 0, kx_export_glb, ".glb", NULL, ".glb", glb_options, 4 + 12 + 77 * 16, 0,
     0, 0, 1},
    /* the file is built whole: per frame a key time and a float per curve (three per joint,
     * at most 77, and three for the root), and one joint's Euler scratch (9 + 3 doubles, 3
     * floats, a key time) */
    {"fbx", ALL_SKELETONS, 0, kx_export_fbx, ".fbx", NULL, ".fbx", fbx_options,
     (77 + 1) * 3 * (8 + 4) + 12 * 8 + 3 * 4 + 8, 0, 0, 0, 1},
    /* mjlab's motion.npz: per source frame its qpos row, per output frame (at most
     * KX_RESAMPLE_MAX_RATIO per source frame) the resampled qpos and qvel and the file's
     * float32 arrays */
    {"tracker", KX_SKEL_BIT(KX_SKEL_G1SKEL34), 0, kx_export_tracker, "_tracker.npz", NULL,
     "_tracker.npz", tracker_options,
     KX_TRACKER_SOURCE_BYTES + KX_RESAMPLE_MAX_RATIO *KX_TRACKER_FRAME_BYTES, 0, 1, 1, 1},
};

int kx_format_count(void) { return (int)(sizeof kx_formats / sizeof kx_formats[0]); }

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

static int named(const char *const *names, int n, const char *name) {
  for (int i = 0; i < n; i++)
    if (strcmp(names[i], name) == 0)
      return 1;
  return 0;
}

/* "npz, bvh": the implemented formats of the skeletons in `bits`, in table order. */
static void supported_list(unsigned bits, char *out, size_t cap) {
  size_t len = 0;
  out[0] = '\0';
  for (int f = 0; f < kx_format_count() && len < cap; f++) {
    const kx_format_desc *d = kx_format_at(f);
    if (d->export_fn != NULL && (d->skeletons & bits) != 0)
      len += (size_t)snprintf(out + len, cap - len, "%s%s", len ? ", " : "", d->name);
  }
}

/* A known format that the name matches but for case ("NPZ"), NULL when none. */
static const kx_format_desc *find_nocase(const char *name) {
  for (int i = 0; i < kx_format_count(); i++)
    if (strcasecmp(kx_formats[i].name, name) == 0)
      return &kx_formats[i];
  return NULL;
}

int kx_formats_resolve(kx_skel_id skel, int given, const char *const *names, int n,
                       const kx_format_desc **out, int *n_out, kx_error *err) {
  const char *sname = kx_skel_name(skel);
  unsigned bit = KX_SKEL_BIT(skel);
  int k = 0;
  char list[96];
  if (given) {
    int matched = 0;
    for (int f = 0; f < kx_format_count(); f++) {
      const kx_format_desc *d = kx_format_at(f);
      if (!named(names, n, d->name))
        continue;
      matched++;
      if (d->export_fn == NULL || (d->skeletons & bit) == 0) {
        supported_list(bit, list, sizeof list);
        return kx_fail(err, KX_E_UNSUPPORTED_FORMAT,
                       "formats: '%s' is not supported for %s (%s supports %s)", d->name, sname,
                       sname, list);
      }
      if (k < KX_MAX_FORMATS)
        out[k++] = d;
    }
    /* The names are distinct, so a shortfall means a name the table lacks. */
    for (int i = 0; matched < n && i < n; i++)
      if (kx_format_find(names[i]) == NULL) {
        supported_list(bit, list, sizeof list);
        const kx_format_desc *nocase = find_nocase(names[i]);
        if (nocase != NULL)
          return kx_fail(err, KX_E_UNSUPPORTED_FORMAT,
                         "formats: '%s' is not a known format; names are lower case: '%s'? "
                         "(%s supports %s)",
                         names[i], nocase->name, sname, list);
        return kx_fail(err, KX_E_UNSUPPORTED_FORMAT,
                       "formats: '%s' is not a known format (%s supports %s)", names[i], sname,
                       list);
      }
  } else {
    for (int f = 0; f < kx_format_count() && k < KX_MAX_FORMATS; f++) {
      const kx_format_desc *d = kx_format_at(f);
      if (d->export_fn != NULL && (d->defaults & bit) != 0)
        out[k++] = d;
    }
  }
  if (k == 0)
    return kx_fail(err, KX_E_UNSUPPORTED_FORMAT, "formats: no format can be written for %s", sname);
  *n_out = k;
  return 0;
}
