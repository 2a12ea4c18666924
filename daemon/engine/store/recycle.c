/* Replaced versions kept for reuse as temporaries; see recycle.h for when. */
#include "store/recycle.h"

#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/xattr.h>
#include <unistd.h>

#include "common/kx_clock.h"
#include "store/confine.h"


static const char *ext_of(const char *name) {
  const char *dot = strrchr(name, '.');
  return dot ? dot : "";
}

void kx_recycle_init(kx_recycle *r, int root_fd) {
  memset(r, 0, sizeof *r);
  pthread_mutex_init(&r->mu, NULL);
  r->root_fd = root_fd;
}

int kx_recycle_keep(kx_recycle *r, int dfd, const char *rel, const char *name) {
  struct stat old, cur;
  if (strlen(name) > KX_NAME_BYTES || fstatat(dfd, name, &old, AT_SYMLINK_NOFOLLOW) < 0 ||
      fstatat(dfd, kx_path_base(rel), &cur, AT_SYMLINK_NOFOLLOW) < 0)
    return 0;
  if (!S_ISREG(old.st_mode) || old.st_nlink != 1 || old.st_size > KX_RECYCLE_MAX_BYTES ||
      old.st_mode != cur.st_mode || old.st_uid != cur.st_uid || old.st_gid != cur.st_gid ||
      old.st_dev != cur.st_dev)
    return 0;
  const size_t dl = kx_path_dir_len(rel);
  pthread_mutex_lock(&r->mu);
  const int kept = r->n < KX_RECYCLE_MAX;
  if (kept) {
    kx_recycled *e = &r->e[r->n++];
    memcpy(e->dir, rel, dl);
    e->dir[dl] = '\0';
    snprintf(e->name, sizeof e->name, "%s", name);
    e->dev = old.st_dev, e->ino = old.st_ino, e->mode = old.st_mode;
    e->uid = old.st_uid, e->gid = old.st_gid;
    e->at_ns = kx_now_ns();
  }
  pthread_mutex_unlock(&r->mu);
  return kept;
}

/* Under mu: the newest kept version in rel's folder with the extension of rel's name, else
 * the newest in that folder (its pages are the likeliest still cached); -1 none. */
static int find(const kx_recycle *r, const char *rel, size_t dl) {
  const char *want = ext_of(kx_path_base(rel));
  int best = -1, best_ext = 0;
  for (int i = 0; i < r->n; i++) {
    const kx_recycled *e = &r->e[i];
    if (strlen(e->dir) != dl || memcmp(e->dir, rel, dl) != 0)
      continue;
    const int same_ext = strcmp(ext_of(e->name), want) == 0;
    if (best < 0 || same_ext > best_ext || (same_ext == best_ext && e->at_ns > r->e[best].at_ns))
      best = i, best_ext = same_ext;
  }
  return best;
}

/* Whether the file open on fd is still the version kept as e, unseen by anyone else. */
static int reusable(int fd, const kx_recycled *e) {
  struct stat sb;
  if (fstat(fd, &sb) < 0 || sb.st_dev != e->dev || sb.st_ino != e->ino || sb.st_nlink != 1 ||
      sb.st_mode != e->mode || sb.st_uid != e->uid || sb.st_gid != e->gid)
    return 0;
  ssize_t nx = flistxattr(fd, NULL, 0);
  if (nx != 0 && !(nx < 0 && errno == ENOTSUP))
    return 0;
  /* A write lease is granted only while no other descriptor has the file open (a reader,
   * an mmap); it is given back at once. An open in between breaks it with SIGURG, ignored
   * by default (SIGIO, the default signal, would end the process). */
  if (fcntl(fd, F_SETSIG, SIGURG) < 0 || fcntl(fd, F_SETLEASE, F_WRLCK) < 0)
    return 0;
  fcntl(fd, F_SETLEASE, F_UNLCK);
  return 1;
}

int kx_recycle_open(kx_recycle *r, int dfd, const char *rel, char tmp[KX_NAME_BYTES + 1]) {
  kx_recycled e;
  pthread_mutex_lock(&r->mu);
  const int i = find(r, rel, kx_path_dir_len(rel));
  if (i >= 0) {
    e = r->e[i];
    r->e[i] = r->e[--r->n];
  }
  pthread_mutex_unlock(&r->mu);
  if (i < 0)
    return -1;
  int fd = openat(dfd, e.name, O_WRONLY | O_NOFOLLOW | O_CLOEXEC);
  if (fd >= 0 && reusable(fd, &e)) {
    memcpy(tmp, e.name, strlen(e.name) + 1);
    return fd;
  }
  if (fd >= 0)
    close(fd);
  unlinkat(dfd, e.name, 0); /* ours (a temporary's name): removed as before */
  return -1;
}

void kx_recycle_expire(kx_recycle *r, uint64_t age_ns) {
  const uint64_t now = kx_now_ns();
  for (;;) {
    kx_recycled e;
    int got = 0;
    pthread_mutex_lock(&r->mu);
    for (int i = 0; i < r->n && !got; i++)
      if (age_ns == 0 || now - r->e[i].at_ns >= age_ns) {
        e = r->e[i];
        r->e[i] = r->e[--r->n];
        got = 1;
      }
    pthread_mutex_unlock(&r->mu);
    if (!got)
      return;
    int dfd = kx_confine_resolve(r->root_fd, e.dir, 0);
    if (dfd >= 0) {
      unlinkat(dfd, e.name, 0);
      close(dfd);
    }
  }
}

void kx_recycle_free(kx_recycle *r) {
  kx_recycle_expire(r, 0);
  pthread_mutex_destroy(&r->mu);
}
