/* The arrays one `push` (without --each) sends: one file's arrays as they are, or several
 * files' arrays stacked into a batch [B, ...], which must then match array for array. */
#ifndef KX_PUSH_BATCH_H
#define KX_PUSH_BATCH_H

#include "kxclient.h"
#include "motion/motion.h"
#include "import/npz_read.h"

/* Unbatched views for one file, stacked copies for several; `owned` holds the copies. */
typedef struct kx_push_set {
  int n;
  kx_client_array arrays[KX_MOTION_MAX_ARRAYS];
  void *owned[KX_MOTION_MAX_ARRAYS];
} kx_push_set;

/* Builds the set from the n_files files read into z (paths name them in messages); arrays
 * of other dtypes are skipped with a warning on stderr. */
/* A file push cannot send as it is (a BVH, a CSV, an AMASS NPZ): *err, as reading it left
 * it (or, for z, not set yet), gets the way out: push --each or convert read those. Returns
 * 1 when it is such a file, else 0. z: the file as read, NULL when reading failed. */
int kx_push_not_kimodo(const char *path, const kx_npz *z, kx_error *err);

int kx_push_set_build(kx_npz *z, char **paths, int n_files, kx_push_set *s, kx_error *err);
/* Fails unless file f holds the same pushed arrays as file 0, with the same dtypes and
 * shapes. */
int kx_push_set_check(const kx_npz *z0, const char *path0, const kx_npz *zf, const char *pathf,
                      kx_error *err);
void kx_push_set_free(kx_push_set *s);

#endif
