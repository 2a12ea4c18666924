/* All-or-nothing staging in a local folder: every file of a request is written to a
 * temporary beside its target and renamed into place at commit; a failure puts back what
 * was there. Files are only ever touched through a confined folder fd and a single name, and
 * final names are never followed (fstatat/renameat act on the link). */
#include "store/stage.h"
#include "store/store.h"

_Static_assert(2 * sizeof(kx_staged_file) <= KX_STORE_FILE_BYTES &&
                   2 * KX_PATH_MAX <= KX_STORE_DIR_BYTES,
               "store.h's per-file and per-folder bounds cover the staging arrays");

#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "store/confine.h"
#include "store/path.h"

#define KX_RETRIES 16

/* kx_staged_file.committed: */
enum {
  KX_STAGED = 0,    /* only the temporary exists */
  KX_PLACED = 1,    /* renamed into place (nothing was there), or committed */
  KX_EXCHANGED = 2, /* swapped with the old target, which now sits at the temporary name */
  KX_BACKED_UP = 3, /* renamed over the old target, which sits at f->tmp (now its backup) */
  KX_UNDONE = 4,    /* the old target is back; nothing of ours is left */
};

/* Process-wide so concurrent workers never pick the same temporary name. */
static atomic_uint_fast64_t kx_tmp_counter;
/* Set once openat2 fails with ENOSYS/EPERM, so the fallback does not try it every call. */
static atomic_int kx_test_fallback;


void kx_stage_init(kx_stage *st, int root_fd, int overwrite, int do_fsync) {
  memset(st, 0, sizeof *st);
  st->root_fd = root_fd;
  st->overwrite = overwrite;
  st->fsync = do_fsync;
  st->dir_fd = -1;
}

static void cache_drop(kx_stage *st) {
  if (st->dir_fd >= 0)
    close(st->dir_fd);
  st->dir_fd = -1;
}

void kx_stage_free(kx_stage *st) {
  cache_drop(st);
  free(st->files);
  free(st->dirs);
  st->files = NULL;
  st->dirs = NULL;
  st->n_files = st->cap_files = st->n_dirs = st->cap_dirs = 0;
}

/* Defensive: rel comes from kx_name_output, but the stage never trusts it. The folder
 * part must leave room for a temporary's name beside the target. */
static int check_rel(const char *rel, kx_error *err) {
  size_t len = rel ? strlen(rel) : 0;
  if (len == 0 || rel[0] == '/' || len >= KX_PATH_MAX)
    return kx_fail(err, KX_E_BAD_PATH, "output: '" KX_PATH_FMT "' is not a relative path",
                   KX_PATH_ARG(rel ? rel : ""));
  const char *p = rel;
  for (;;) {
    const char *slash = strchrnul(p, '/');
    size_t n = (size_t)(slash - p);
    if (n == 0 || kx_name_is_dot(p, n) || n > KX_NAME_BYTES)
      return kx_fail(err, KX_E_BAD_PATH, "output: '" KX_PATH_FMT "' has a bad component",
                     KX_PATH_ARG(rel));
    if (!*slash)
      break;
    p = slash + 1;
  }
  size_t dlen = p == rel ? 0 : (size_t)(p - 1 - rel);
  if (dlen + 1 + KX_NAME_BYTES >= KX_PATH_MAX)
    return kx_fail(err, KX_E_BAD_PATH, "output: '" KX_PATH_FMT "' is too long", KX_PATH_ARG(rel));
  return 0;
}


static void dir_copy(char out[KX_PATH_MAX], const char *rel) {
  size_t n = kx_path_dir_len(rel);
  memcpy(out, rel, n);
  out[n] = '\0';
}

static int record_dir(kx_stage *st, const char *dir) {
  if (st->n_dirs == st->cap_dirs) {
    int cap = st->cap_dirs ? st->cap_dirs * 2 : 4;
    void *p = realloc(st->dirs, (size_t)cap * sizeof *st->dirs);
    if (!p)
      return -1;
    st->dirs = p;
    st->cap_dirs = cap;
  }
  snprintf(st->dirs[st->n_dirs++], KX_PATH_MAX, "%s", dir);
  return 0;
}

#define KX_WALK_MISSING (-2)
#define KX_WALK_VANISHED (-3) /* a folder on the way was removed under us: walk again */

/* Resolves the folder part of rel (dir_len bytes) one prefix at a time from the root, so the
 * failing component is known. create=0: returns KX_WALK_MISSING at the first missing folder
 * (nothing below it can exist). create=1: makes missing folders and records them.
 * Returns the folder's fd, KX_WALK_MISSING, or -1 with *err set. */
static int walk_dirs(kx_stage *st, const char *rel, size_t dir_len, int create, kx_error *err) {
  char prefix[KX_PATH_MAX];
  memcpy(prefix, rel, dir_len);
  prefix[dir_len] = '\0';
  /* Usually the folder exists: one resolution. The walk below is for missing folders, and
   * for errors, where it names the component at fault. */
  int whole = kx_confine_resolve(st->root_fd, prefix, 0);
  if (whole >= 0)
    return whole;
  /* With openat2 each prefix is resolved from the root, so links that stay inside are
   * followed; without it every link is refused, so one step from the parent is the same. */
  int from_root = kx_confine_have_openat2();
  int parent = openat(st->root_fd, ".", O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (parent < 0)
    return kx_confine_fail(err, "", errno);
  size_t pos = 0;
  while (pos < dir_len) {
    size_t end = pos;
    while (end < dir_len && rel[end] != '/') end++;
    memcpy(prefix, rel, end);
    prefix[end] = '\0';
    const char *name = prefix + pos;
    int fd = -ENOENT;
    for (int attempt = 0; attempt < KX_RETRIES && fd == -ENOENT; attempt++) {
      fd = from_root ? kx_confine_resolve(st->root_fd, prefix, 0)
                     : kx_confine_open_component(parent, name);
      if (fd != -ENOENT)
        break;
      struct stat sb;
      if (fstatat(parent, name, &sb, AT_SYMLINK_NOFOLLOW) == 0) {
        if (S_ISLNK(sb.st_mode)) {
          close(parent);
          return kx_fail(err, KX_E_BAD_PATH,
                         "output: '" KX_PATH_FMT "' is a symbolic link that leads nowhere",
                         KX_PATH_ARG(prefix));
        }
        continue; /* appeared meanwhile: resolve again */
      }
      if (errno != ENOENT) {
        fd = -errno;
        break;
      }
      if (!create) {
        close(parent);
        return KX_WALK_MISSING;
      }
      if (mkdirat(parent, name, 0755) == 0) {
        if (record_dir(st, prefix) < 0) {
          unlinkat(parent, name, AT_REMOVEDIR);
          close(parent);
          return kx_fail(err, KX_E_INTERNAL, "out of memory");
        }
      } else if (errno == ENOENT) { /* another request's abort removed `parent` */
        close(parent);
        return KX_WALK_VANISHED;
      } else if (errno != EEXIST) { /* EEXIST: another request made it first */
        fd = -errno;
        break;
      }
    }
    close(parent);
    if (fd < 0)
      return kx_confine_fail(err, prefix, -fd);
    parent = fd;
    pos = end + 1;
  }
  return parent;
}

/* ---- the stage's folder cache ---------------------------------------------------
 * Consecutive files of a request usually share a folder, so the stage keeps the last one
 * open (st->dir_fd) for check, open, commit and abort, instead of resolving it from the
 * root for every file. kx_stage_check may also remember a folder as KX_WALK_MISSING. */

static int cache_is(const kx_stage *st, const char *rel, size_t dlen) {
  return st->dir_fd != -1 && strlen(st->dir) == dlen && memcmp(st->dir, rel, dlen) == 0;
}

/* Takes ownership of fd (or records KX_WALK_MISSING). */
static void cache_set(kx_stage *st, const char *rel, size_t dlen, int fd) {
  cache_drop(st);
  memcpy(st->dir, rel, dlen);
  st->dir[dlen] = '\0';
  st->dir_fd = fd;
}

/* The folder of rel, which must exist: a directory fd owned by the stage, or -errno.
 * *fresh (may be NULL) tells whether it was opened by this call. */
static int cache_resolve(kx_stage *st, const char *rel, int *fresh) {
  size_t dlen = kx_path_dir_len(rel);
  if (fresh)
    *fresh = 0;
  if (cache_is(st, rel, dlen) && st->dir_fd >= 0)
    return st->dir_fd;
  char dir[KX_PATH_MAX];
  dir_copy(dir, rel);
  int fd = kx_confine_resolve(st->root_fd, dir, 0);
  if (fd < 0) {
    cache_drop(st);
    return fd;
  }
  cache_set(st, rel, dlen, fd);
  if (fresh)
    *fresh = 1;
  return fd;
}

/* Checks rel and finds (create=0) or makes (create=1) its folder: an fd owned by the stage,
 * KX_WALK_MISSING (create=0: a folder on the way does not exist), KX_WALK_VANISHED, or -1
 * with *err set. */
static int stage_folder(kx_stage *st, const char *rel, int create, kx_error *err) {
  if (check_rel(rel, err) < 0)
    return -1;
  size_t dlen = kx_path_dir_len(rel);
  if (cache_is(st, rel, dlen) && (st->dir_fd >= 0 || !create))
    return st->dir_fd;
  int fd = walk_dirs(st, rel, dlen, create, err);
  if (fd >= 0 || fd == KX_WALK_MISSING)
    cache_set(st, rel, dlen, fd);
  return fd;
}

int kx_stage_check(kx_stage *st, const char *rel, kx_error *err) {
  int dfd = stage_folder(st, rel, 0, err);
  if (dfd == KX_WALK_MISSING)
    return 0;
  if (dfd < 0)
    return -1;
  struct stat sb;
  if (fstatat(dfd, kx_path_base(rel), &sb, AT_SYMLINK_NOFOLLOW) == 0) {
    /* Overwriting would not help, so this is bad_path rather than exists. */
    if (S_ISDIR(sb.st_mode))
      return kx_fail(err, KX_E_BAD_PATH, "output: '" KX_PATH_FMT "' is a folder", KX_PATH_ARG(rel));
    if (!st->overwrite)
      return kx_fail(err, KX_E_EXISTS, "output: '" KX_PATH_FMT "' already exists",
                     KX_PATH_ARG(rel));
    return 0;
  }
  if (errno == ENOENT)
    return 0;
  return kx_fail(err, KX_E_IO_ERROR, "output: '" KX_PATH_FMT "': %s", KX_PATH_ARG(rel),
                 strerror(errno));
}

/* The process id for the temporaries' names, asked once (a system call per name otherwise)
 * and again in a forked child. */
static atomic_long kx_pid_cached;
static void pid_forget(void) { atomic_store(&kx_pid_cached, 0); }
static void pid_at_fork(void) { pthread_atfork(NULL, NULL, pid_forget); }
static long our_pid(void) {
  static pthread_once_t once = PTHREAD_ONCE_INIT;
  pthread_once(&once, pid_at_fork);
  long pid = atomic_load(&kx_pid_cached);
  if (pid == 0) {
    pid = (long)getpid();
    atomic_store(&kx_pid_cached, pid);
  }
  return pid;
}

/* "<prefix><pid>-<counter>-<name>", the name cut so the whole stays a valid file name. */
static void tmp_name(char out[KX_NAME_BYTES + 1], const char *name) {
  uint_fast64_t n = atomic_fetch_add(&kx_tmp_counter, 1);
  int k =
      snprintf(out, KX_NAME_BYTES + 1, KX_TMP_PREFIX "%ld-%llu-", our_pid(), (unsigned long long)n);
  snprintf(out + k, (size_t)(KX_NAME_BYTES + 1 - k), "%s", name);
}

int kx_stage_open(kx_stage *st, const char *rel, kx_error *err) {
  if (st->n_files == st->cap_files) {
    int cap = st->cap_files ? st->cap_files * 2 : 8;
    void *p = realloc(st->files, (size_t)cap * sizeof *st->files);
    if (!p)
      return kx_fail(err, KX_E_INTERNAL, "out of memory");
    st->files = p;
    st->cap_files = cap;
  }
  char tmp[KX_NAME_BYTES + 1];
  int e = 0;
  /* ENOENT: another request's abort removed the folder between our walk and our open (or
   * after the stage cached it): walk again. */
  for (int attempt = 0; attempt < KX_RETRIES; attempt++) {
    int dfd = stage_folder(st, rel, 1, err);
    if (dfd == KX_WALK_VANISHED) {
      e = ENOENT;
      continue;
    }
    if (dfd < 0)
      return -1;
    int fd = st->recycle != NULL ? kx_recycle_open(st->recycle, dfd, rel, tmp) : -1;
    const int reused = fd >= 0;
    for (int i = 0; !reused && i < 16; i++) {
      tmp_name(tmp, kx_path_base(rel));
      fd = openat(dfd, tmp, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC | O_NOFOLLOW, 0644);
      if (fd >= 0 || errno != EEXIST)
        break;
    }
    e = errno;
    if (fd >= 0) {
      size_t dlen = kx_path_dir_len(rel);
      kx_staged_file *f = &st->files[st->n_files++];
      snprintf(f->rel, sizeof f->rel, "%s", rel);
      snprintf(f->tmp, sizeof f->tmp, "%.*s%s%s", (int)dlen, rel, dlen ? "/" : "", tmp);
      f->committed = KX_STAGED;
      f->reused = reused;
      return fd;
    }
    if (e != ENOENT)
      break;
    cache_drop(st);
  }
  return kx_fail(err, KX_E_IO_ERROR, "output: temporary for '" KX_PATH_FMT "': %s",
                 KX_PATH_ARG(rel), strerror(e));
}

static int place_fail(kx_error *err, const kx_staged_file *f, int e) {
  if (e == EEXIST || e == ENOTEMPTY)
    return kx_fail(err, KX_E_EXISTS, "output: '" KX_PATH_FMT "' already exists",
                   KX_PATH_ARG(f->rel));
  if (e == EISDIR)
    return kx_fail(err, KX_E_BAD_PATH, "output: '" KX_PATH_FMT "' is a folder",
                   KX_PATH_ARG(f->rel));
  return kx_fail(err, KX_E_IO_ERROR, "output: '" KX_PATH_FMT "': %s", KX_PATH_ARG(f->rel),
                 strerror(e));
}

/* No-replace rename; file systems without RENAME_NOREPLACE get link+unlink, which refuses
 * an existing name just as atomically. Returns 0 or -errno. */
static int rename_noreplace(int dfd, const char *tmp, const char *name) {
  if (renameat2(dfd, tmp, dfd, name, RENAME_NOREPLACE) == 0)
    return 0;
  if (errno != EINVAL && errno != ENOSYS)
    return -errno;
  if (linkat(dfd, tmp, dfd, name, 0) < 0)
    return -errno;
  unlinkat(dfd, tmp, 0);
  return 0;
}

void kx_stage_test_fallback(int mode) { atomic_store(&kx_test_fallback, mode); }

static int exchange_at(int dfd, const char *a, const char *b) {
  if (atomic_load(&kx_test_fallback) >= KX_PATHS_NO_EXCHANGE) {
    errno = EINVAL; /* what a file system without RENAME_EXCHANGE answers */
    return -1;
  }
  return renameat2(dfd, a, dfd, b, RENAME_EXCHANGE);
}

static int link_at(int dfd, const char *from, const char *to) {
  if (atomic_load(&kx_test_fallback) >= KX_PATHS_NO_LINK) {
    errno = EPERM; /* what a file system without hard links answers */
    return -1;
  }
  return linkat(dfd, from, dfd, to, 0);
}

/* Sets the old target `name` aside under a fresh temporary name (written to backup), so
 * the start-up sweep removes it after a crash: a hard link where the file system has them
 * (the target never goes missing; returns 0), else a rename (returns 1); or -errno
 * (-ENOENT: no target). */
static int set_aside(int dfd, const char *name, char backup[KX_NAME_BYTES + 1]) {
  int e = EEXIST;
  for (int i = 0; i < 16 && e == EEXIST; i++) {
    tmp_name(backup, name);
    e = link_at(dfd, name, backup) == 0 ? 0 : errno;
  }
  if (e == 0 || e == ENOENT || e == EEXIST)
    return -e;
  /* No hard links here (EPERM, EOPNOTSUPP, EMLINK, ...). The name is new (pid and
   * counter), so this rename replaces nothing. */
  tmp_name(backup, name);
  if (renameat(dfd, name, dfd, backup) < 0)
    return -errno;
  struct stat sb; /* a folder raced in after place_one's check: put it back */
  if (fstatat(dfd, backup, &sb, AT_SYMLINK_NOFOLLOW) == 0 && S_ISDIR(sb.st_mode)) {
    renameat(dfd, backup, dfd, name);
    return -EISDIR;
  }
  return 1;
}

/* Overwrite without RENAME_EXCHANGE: the old target is set aside first and only dropped when
 * the whole request is in place, so a later failure can still put it back. Returns 0, 1 when
 * the target came or went meanwhile (try again), or -1 with *err. */
static int place_backed_up(int dfd, kx_staged_file *f, kx_error *err) {
  const char *name = kx_path_base(f->rel), *tmp = kx_path_base(f->tmp);
  char backup[KX_NAME_BYTES + 1];
  int r = set_aside(dfd, name, backup);
  if (r == -ENOENT) { /* nothing there (any more) */
    r = rename_noreplace(dfd, tmp, name);
    if (r == 0)
      f->committed = KX_PLACED;
    return r == 0 ? 0 : r == -EEXIST ? 1 : place_fail(err, f, -r);
  }
  if (r < 0)
    return place_fail(err, f, -r);
  if (renameat(dfd, tmp, dfd, name) < 0) {
    int e = errno;
    /* A link is simply dropped (renaming it onto its twin would do nothing). */
    if (r == 0)
      unlinkat(dfd, backup, 0);
    else
      renameat(dfd, backup, dfd, name);
    return place_fail(err, f, e);
  }
  /* Our temporary name is gone; from here f->tmp names the backup. */
  size_t off = (size_t)(tmp - f->tmp);
  snprintf(f->tmp + off, sizeof f->tmp - off, "%s", backup);
  f->committed = KX_BACKED_UP;
  return 0;
}

static int place_one(kx_stage *st, kx_staged_file *f, kx_error *err) {
  int dfd = cache_resolve(st, f->rel, NULL);
  if (dfd < 0) {
    char dir[KX_PATH_MAX];
    dir_copy(dir, f->rel);
    return kx_confine_fail(err, dir, -dfd);
  }
  const char *name = kx_path_base(f->rel), *tmp = kx_path_base(f->tmp);
  if (!st->overwrite) {
    int r = rename_noreplace(dfd, tmp, name);
    if (r < 0)
      return place_fail(err, f, -r);
    f->committed = KX_PLACED;
    return 0;
  }
  /* Overwrite: exchange with the old target so a later failure can put it back; without
   * RENAME_EXCHANGE, set the old target aside first. Retried while the target comes and
   * goes under us. */
  int no_exchange = 0;
  for (int attempt = 0; attempt < KX_RETRIES; attempt++) {
    struct stat sb;
    if (fstatat(dfd, name, &sb, AT_SYMLINK_NOFOLLOW) == 0 && S_ISDIR(sb.st_mode))
      return place_fail(err, f, EISDIR);
    if (!no_exchange) {
      if (exchange_at(dfd, tmp, name) == 0) {
        f->committed = KX_EXCHANGED;
        return 0;
      }
      if (errno == EINVAL || errno == ENOSYS) {
        no_exchange = 1; /* no RENAME_EXCHANGE here */
      } else if (errno != ENOENT) {
        return place_fail(err, f, errno);
      } else {
        int r = rename_noreplace(dfd, tmp, name); /* nothing there yet */
        if (r == 0) {
          f->committed = KX_PLACED;
          return 0;
        }
        if (r != -EEXIST)
          return place_fail(err, f, -r);
        continue;
      }
    }
    int r = place_backed_up(dfd, f, err);
    if (r <= 0)
      return r;
  }
  return place_fail(err, f, EAGAIN); /* the target kept appearing and disappearing */
}

/* Takes back what a failed commit placed, newest first. */
static void undo_placed(kx_stage *st) {
  for (int i = st->n_files - 1; i >= 0; i--) {
    kx_staged_file *f = &st->files[i];
    if (f->committed == KX_STAGED || f->committed == KX_UNDONE)
      continue;
    int dfd = cache_resolve(st, f->rel, NULL);
    if (dfd < 0)
      continue;
    const char *name = kx_path_base(f->rel), *tmp = kx_path_base(f->tmp);
    if (f->committed == KX_EXCHANGED) {
      /* The old file goes back; ours returns to the temporary name, removed by abort.
       * If that fails both stay: ours complete, the old one a temporary for the sweep. */
      if (renameat2(dfd, tmp, dfd, name, RENAME_EXCHANGE) == 0)
        f->committed = KX_STAGED;
    } else if (f->committed == KX_BACKED_UP) {
      /* The backup goes back over ours; if that fails both stay, as above. */
      if (renameat(dfd, tmp, dfd, name) == 0)
        f->committed = KX_UNDONE;
    } else {
      unlinkat(dfd, name, 0); /* nothing was there before */
      f->committed = KX_UNDONE;
    }
  }
}

static int fsync_at(int dfd, const char *name) {
  int fd = openat(dfd, name, O_RDONLY | O_NOFOLLOW | O_CLOEXEC);
  if (fd < 0)
    return -errno;
  int r = fsync(fd) < 0 ? -errno : 0;
  close(fd);
  return r;
}

/* Removes the name of an old version a commit replaced, unless it is kept for reuse
 * (recycle.h). An unlink that drops the last
 * link frees the file's pages (tens of microseconds for a large file) unless a descriptor
 * still refers to it: with keep_fd that cost moves to the descriptor's close. O_PATH opens
 * nothing (no read permission needed, no device or FIFO opened) but holds the file. */
static void drop_old(kx_stage *st, int dfd, const char *rel, const char *name) {
  if (st->recycle != NULL && kx_recycle_keep(st->recycle, dfd, rel, name))
    return;
  int fd = st->keep_fd ? openat(dfd, name, O_PATH | O_NOFOLLOW | O_CLOEXEC) : -1;
  unlinkat(dfd, name, 0);
  if (fd >= 0 && st->keep_fd(st->keep_ctx, fd) < 0)
    close(fd);
}

/* The caller closes its fds before commit; commit reopens each temporary read-only and
 * fsyncs it (Linux flushes the inode through any fd), so every file is durable before the
 * first one becomes visible; folders are fsynced after the renames. */
int kx_stage_commit(kx_stage *st, kx_error *err) {
  int i;
  if (st->fsync) {
    for (i = 0; i < st->n_files; i++) {
      kx_staged_file *f = &st->files[i];
      int dfd = cache_resolve(st, f->rel, NULL);
      int r = dfd < 0 ? dfd : fsync_at(dfd, kx_path_base(f->tmp));
      if (r < 0) {
        kx_fail(err, KX_E_IO_ERROR, "output: '" KX_PATH_FMT "': fsync: %s", KX_PATH_ARG(f->rel),
                strerror(-r));
        goto fail;
      }
    }
  }
  for (i = 0; i < st->n_files; i++)
    if (place_one(st, &st->files[i], err) < 0)
      goto fail;
  /* Every file is in place: drop the old versions the exchanges set aside, and fsync each
   * folder once (when the folder changes from the file before; the first always counts). */
  for (i = 0; i < st->n_files; i++) {
    kx_staged_file *f = &st->files[i];
    int fresh = 0;
    int dfd = cache_resolve(st, f->rel, &fresh);
    if (dfd < 0)
      continue;
    if (f->committed == KX_EXCHANGED || f->committed == KX_BACKED_UP) {
      drop_old(st, dfd, f->rel, kx_path_base(f->tmp));
      f->committed = KX_PLACED;
    }
    if (st->fsync && (fresh || i == 0))
      fsync(dfd);
  }
  if (st->fsync) {
    for (i = 0; i < st->n_dirs; i++) {
      char parent[KX_PATH_MAX];
      dir_copy(parent, st->dirs[i]);
      int dfd = kx_confine_resolve(st->root_fd, parent, 0);
      if (dfd >= 0) {
        fsync(dfd);
        close(dfd);
      }
    }
  }
  st->n_dirs = 0; /* the folders now belong to the output */
  return 0;
fail:
  undo_placed(st);
  kx_stage_abort(st);
  return -1;
}

void kx_stage_abort(kx_stage *st) {
  for (int i = 0; i < st->n_files; i++) {
    kx_staged_file *f = &st->files[i];
    if (f->committed != KX_STAGED)
      continue;
    int dfd = cache_resolve(st, f->rel, NULL);
    if (dfd >= 0)
      unlinkat(dfd, kx_path_base(f->tmp), 0);
  }
  cache_drop(st); /* its folder may be one of those removed below */
  /* Newest first, so children go before parents; a folder someone else filled meanwhile
   * stays (ENOTEMPTY). */
  for (int i = st->n_dirs - 1; i >= 0; i--) {
    char parent[KX_PATH_MAX];
    dir_copy(parent, st->dirs[i]);
    int dfd = kx_confine_resolve(st->root_fd, parent, 0);
    if (dfd < 0)
      continue;
    unlinkat(dfd, kx_path_base(st->dirs[i]), AT_REMOVEDIR);
    close(dfd);
  }
  st->n_files = 0;
  st->n_dirs = 0;
}
