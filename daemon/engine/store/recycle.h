/* Replaced versions kept as the next temporaries of their folder. Overwriting a file's
 * cached pages costs the kernel a fraction of making a new file and later freeing the old
 * one's pages (ext4 here: ~60 against ~190 us of system time for a request's 1.3 MB).
 * A version is kept, and later written over, only while nothing else can see it change:
 * - kept when the commit has set it aside under a temporary name, as a regular file of at
 *   most KX_RECYCLE_MAX_BYTES with one link, whose mode, owner and group are those of the
 *   new version beside it;
 * - reused only when it is still that inode with one link, without extended attributes,
 *   and no one has it open (a write lease, at once given back, is granted only then);
 *   else it is removed as before. A reader who had it open keeps the bytes it had.
 * At most KX_RECYCLE_MAX are kept; one unused for KX_RECYCLE_AGE_NS is removed at the next
 * kx_recycle_expire, all of them at kx_recycle_free. They are temporaries (KX_TMP_PREFIX),
 * so the start-up sweep also removes any a crash left. */
#ifndef KX_RECYCLE_H
#define KX_RECYCLE_H

#include <pthread.h>
#include <stdint.h>
#include <sys/types.h>

#include "store/path.h"

#define KX_RECYCLE_MAX 16
#define KX_RECYCLE_AGE_NS 1000000000ull
/* Larger versions are freed as before: the kept ones hold at most 16 x 64 MiB of disk. */
#define KX_RECYCLE_MAX_BYTES (64ll << 20)

typedef struct kx_recycled {
  char dir[KX_PATH_MAX]; /* its folder, relative to the root ("" the root) */
  char name[KX_NAME_BYTES + 1];
  dev_t dev;
  ino_t ino;
  mode_t mode;
  uid_t uid;
  gid_t gid;
  uint64_t at_ns; /* when it was kept */
} kx_recycled;

typedef struct kx_recycle {
  pthread_mutex_t mu;
  int root_fd;
  int n;
  kx_recycled e[KX_RECYCLE_MAX];
} kx_recycle;

void kx_recycle_init(kx_recycle *r, int root_fd);
/* The old version of rel's target now at temporary `name` in folder dfd (rel's folder),
 * the new version at rel: 1 when it is kept, 0 when the caller removes it. */
int kx_recycle_keep(kx_recycle *r, int dfd, const char *rel, const char *name);
/* A kept version in rel's folder (dfd), opened for writing from its start: its fd, its
 * temporary name in tmp; or -1 (none that may be written over: those met are removed). */
int kx_recycle_open(kx_recycle *r, int dfd, const char *rel, char tmp[KX_NAME_BYTES + 1]);
/* Removes the kept versions unused for age_ns (0: all). Any thread. */
void kx_recycle_expire(kx_recycle *r, uint64_t age_ns);
/* Removes every kept version and frees r. */
void kx_recycle_free(kx_recycle *r);

#endif
