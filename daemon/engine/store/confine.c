/* Confinement below the output root: every folder is resolved from the root fd with
 * openat2(RESOLVE_BENEATH), so a symbolic link that stays inside the root is followed and one
 * that leaves it (or is absolute) fails; without openat2 each component is opened with
 * O_NOFOLLOW and every link is refused. */
#include "store/confine.h"

#include <errno.h>
#include <fcntl.h>
#include <linux/openat2.h>
#include <stdatomic.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <unistd.h>

#include "store/path.h"

/* Set once openat2 fails with ENOSYS/EPERM, so the fallback does not try it every call. */
static atomic_int kx_no_openat2;

static int open_beneath(int root_fd, const char *dir) {
  struct open_how how = {
      .flags = O_RDONLY | O_DIRECTORY | O_CLOEXEC,
      .resolve = RESOLVE_BENEATH | RESOLVE_NO_MAGICLINKS,
  };
  for (int i = 0; i < 8; i++) {
    long fd = syscall(SYS_openat2, root_fd, dir, &how, sizeof how);
    if (fd >= 0)
      return (int)fd;
    /* EAGAIN: the kernel saw a concurrent rename and could not prove confinement. */
    if (errno != EAGAIN && errno != EINTR)
      return -errno;
  }
  return -EAGAIN;
}

/* Folder `name` (one component) in dfd, never through a symbolic link (-ELOOP for one). */
int kx_confine_open_component(int dfd, const char *name) {
  int fd = openat(dfd, name, O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
  if (fd >= 0)
    return fd;
  int e = errno;
  struct stat sb;
  /* O_NOFOLLOW|O_DIRECTORY reports a link as ENOTDIR; tell the two apart. */
  if ((e == ENOTDIR || e == ELOOP) && fstatat(dfd, name, &sb, AT_SYMLINK_NOFOLLOW) == 0)
    e = S_ISLNK(sb.st_mode) ? ELOOP : ENOTDIR;
  return -e;
}

/* The fallback: one component at a time, no symbolic link at all (-ELOOP for one). */
static int walk_beneath(int root_fd, const char *dir) {
  int fd = openat(root_fd, ".", O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0)
    return -errno;
  const char *p = dir;
  while (*p) {
    const char *slash = strchrnul(p, '/');
    size_t n = (size_t)(slash - p);
    char comp[KX_NAME_BYTES + 1];
    if (n > KX_NAME_BYTES) {
      close(fd);
      return -ENAMETOOLONG;
    }
    if (n > 0 && !(n == 1 && p[0] == '.')) {
      if (n == 2 && p[0] == '.' && p[1] == '.') {
        close(fd);
        return -EXDEV;
      }
      memcpy(comp, p, n);
      comp[n] = '\0';
      int next = kx_confine_open_component(fd, comp);
      close(fd);
      if (next < 0)
        return next;
      fd = next;
    }
    p = *slash ? slash + 1 : slash;
  }
  return fd;
}

int kx_confine_have_openat2(void) {
  return !atomic_load_explicit(&kx_no_openat2, memory_order_relaxed);
}

/* Returns a directory fd or -errno. */
int kx_confine_resolve(int root_fd, const char *dir, int walk) {
  const char *d = *dir ? dir : ".";
  if (!walk && kx_confine_have_openat2()) {
    int fd = open_beneath(root_fd, d);
    /* ENOSYS: kernel before 5.6; EPERM: seccomp filters of older container runtimes. */
    if (fd != -ENOSYS && fd != -EPERM)
      return fd;
    atomic_store_explicit(&kx_no_openat2, 1, memory_order_relaxed);
  }
  return walk_beneath(root_fd, dir);
}

int kx_confine_fail(kx_error *err, const char *dir, int e) {
  switch (e) {
  case EXDEV:
    return kx_fail(err, KX_E_BAD_PATH,
                   "output: '" KX_PATH_FMT "' leaves the output root through a symbolic link",
                   KX_PATH_ARG(dir));
  case ELOOP:
    return kx_fail(err, KX_E_BAD_PATH,
                   "output: '" KX_PATH_FMT
                   "' goes through a symbolic link that is not followed here",
                   KX_PATH_ARG(dir));
  case ENOTDIR:
    return kx_fail(err, KX_E_BAD_PATH, "output: '" KX_PATH_FMT "' exists and is not a folder",
                   KX_PATH_ARG(dir));
  case ENAMETOOLONG:
    return kx_fail(err, KX_E_BAD_PATH, "output: '" KX_PATH_FMT "' is too long", KX_PATH_ARG(dir));
  default:
    return kx_fail(err, KX_E_IO_ERROR, "output: folder '" KX_PATH_FMT "': %s", KX_PATH_ARG(dir),
                   strerror(e));
  }
}

int kx_confine_open_dir(int root_fd, const char *dir, int walk, kx_error *err) {
  int fd = kx_confine_resolve(root_fd, dir ? dir : "", walk);
  if (fd < 0)
    return kx_confine_fail(err, dir ? dir : "", -fd);
  return fd;
}

int kx_confine_open_root(const char *root, kx_error *err) {
  if (!root || !*root)
    return kx_fail(err, KX_E_IO_ERROR, "output root: empty path");
  size_t len = strlen(root);
  if (len >= KX_PATH_MAX)
    return kx_fail(err, KX_E_IO_ERROR, "output root: path too long");
  char buf[KX_PATH_MAX];
  memcpy(buf, root, len + 1);
  int mkdir_errno = 0;
  for (size_t i = 1; i <= len; i++) {
    if (buf[i] != '/' && buf[i] != '\0')
      continue;
    char c = buf[i];
    buf[i] = '\0';
    if (mkdir(buf, 0755) < 0 && errno != EEXIST && !mkdir_errno)
      mkdir_errno = errno;
    buf[i] = c;
  }
  int fd = open(root, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) {
    int e = (errno == ENOENT && mkdir_errno) ? mkdir_errno : errno;
    return kx_fail(err, KX_E_IO_ERROR, "output root '" KX_PATH_FMT "': %s", KX_PATH_ARG(root),
                   strerror(e));
  }
  return fd;
}

/* ---- staging ------------------------------------------------------------- */
