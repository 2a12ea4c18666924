#include "store/root_lock.h"

#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <unistd.h>

void kx_root_lock_release(kx_root_lock *l) {
  for (int i = 0; i < l->n; i++) close(l->fds[i]);
  l->n = 0;
}

/* Shared locks on the folders above path (a real path), nearest first. Returns 0, or -1
 * with *err naming the held root path is inside. A folder that cannot be opened or locked
 * (no read permission, no locks there) is passed over. */
static int lock_above(const char *path, kx_root_lock *l, kx_error *err) {
  char dir[PATH_MAX];
  snprintf(dir, sizeof dir, "%s", path);
  for (char *slash = strrchr(dir, '/'); slash != NULL && l->n < KX_ROOT_LOCK_MAX;
       slash = strrchr(dir, '/')) {
    if (slash == dir)
      slash[1] = '\0'; /* "/" itself, then stop */
    else
      *slash = '\0';
    int fd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (fd >= 0 && flock(fd, LOCK_SH | LOCK_NB) != 0) {
      const int e = errno;
      close(fd);
      fd = -1;
      if (e == EWOULDBLOCK)
        return kx_fail(err, KX_E_IO_ERROR,
                       "output root '%s' lies inside '%s', the output root of another "
                       "kimodo-exportd or kimodo-export convert; refusing to start",
                       path, dir);
    }
    if (fd >= 0)
      l->fds[l->n++] = fd;
    if (strcmp(dir, "/") == 0)
      break;
  }
  return 0;
}

int kx_root_lock_take(int root_fd, const char *root, kx_root_lock *l, char *why, size_t cap,
                      kx_error *err) {
  l->n = 0;
  char *real = realpath(root, NULL);
  if (real != NULL && lock_above(real, l, err) < 0) {
    free(real);
    kx_root_lock_release(l);
    return -1;
  }
  if (flock(root_fd, LOCK_EX | LOCK_NB) == 0) {
    free(real);
    return 1;
  }
  const int e = errno;
  kx_root_lock_release(l);
  if (e == EWOULDBLOCK) {
    kx_fail(err, KX_E_IO_ERROR,
            "another kimodo-exportd, or a kimodo-export convert, is already using output root "
            "'%s' or a folder below it (it holds its lock); refusing to start",
            real ? real : root);
    free(real);
    return -1;
  }
  free(real);
  snprintf(why, cap, "%s", strerror(e)); /* ENOLCK on some NFS */
  return 0;
}
