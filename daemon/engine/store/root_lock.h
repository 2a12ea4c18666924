/* Holding a local output root: an exclusive flock on the root folder and a shared one on
 * every folder above it. A root inside a held one (its shared lock meets the other's
 * exclusive one) and a root around a held one (its exclusive lock meets the other's shared
 * ones) are refused at start like the same root twice, so two stores never sweep each
 * other's temporaries. The locks last while the descriptors are open. */
#ifndef KX_STORE_ROOT_LOCK_H
#define KX_STORE_ROOT_LOCK_H

#include <stddef.h>

#include "common/kx_error.h"

#define KX_ROOT_LOCK_MAX 64 /* folders above a root that are locked; deeper ones are not */

typedef struct kx_root_lock {
  int n;
  int fds[KX_ROOT_LOCK_MAX]; /* the folders above the root, nearest first */
} kx_root_lock;

/* Locks root (root_fd is its folder, opened). Returns 1 held; 0 when the file system has
 * no locks (why says so: usable, but never swept); -1 refused (io_error naming the other
 * root, or the one it is inside). */
int kx_root_lock_take(int root_fd, const char *root, kx_root_lock *l, char *why, size_t cap,
                      kx_error *err);
void kx_root_lock_release(kx_root_lock *l);

#endif
