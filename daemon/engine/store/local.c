/* The local store: a request's files staged in the output root (stage.c) and published
 * by renames; recovery sweeps the temporaries a crash left. See store.h for the promise. */
#include <dirent.h>
#include <stdio.h>
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "store/confine.h"
#include "store/path.h"
#include "store/recycle.h"
#include "store/root_lock.h"
#include "store/stage.h"
#include "store/store.h"

/* The deepest folder a stem can name: every component takes at least a byte and a '/', so
 * the sweep reaches every temporary the daemon can create. It holds one directory open per
 * level, about 512 descriptors at the bottom, well within the usual limit of 1024 at start. */
#define KX_SWEEP_DEPTH (KX_STEM_MAX / 2)

typedef struct local_store {
  kx_store base;
  int root_fd;
  int fsync;
  int locked; /* the root's flock is held: recovery may sweep */
  char lock_error[128];
  kx_root_lock above; /* the shared locks on the folders above the root */
  /* kx_store_defer_release: the last descriptors of replaced files, closed by
   * kx_store_release_replaced (or close) */
  pthread_mutex_t held_mu;
  atomic_int defer;
  int n_held;
  int held[KX_STORE_HELD_MAX];
  atomic_int reuse; /* kx_store_reuse_replaced */
  kx_recycle recycle;
} local_store;

typedef struct local_txn {
  kx_store_txn base;
  kx_stage st;
} local_txn;

typedef struct local_file {
  kx_store_file base;
  kx_file_sink fs;
  int fd;
  int reused; /* a replaced version written over: cut to what was written at the end */
} local_file;

/* Takes ownership of dfd. Symbolic links are never followed. */
static int sweep(int dfd, int depth) {
  DIR *d = fdopendir(dfd);
  if (!d) {
    close(dfd);
    return 0;
  }
  int count = 0;
  struct dirent *e;
  while ((e = readdir(d)) != NULL) {
    const char *name = e->d_name;
    if (kx_name_is_dot(name, strlen(name)))
      continue;
    unsigned char type = e->d_type;
    if (type == DT_UNKNOWN) {
      struct stat sb;
      if (fstatat(dirfd(d), name, &sb, AT_SYMLINK_NOFOLLOW) < 0)
        continue;
      type = S_ISDIR(sb.st_mode) ? DT_DIR : S_ISREG(sb.st_mode) ? DT_REG : DT_LNK;
    }
    if (type == DT_DIR) {
      if (depth >= KX_SWEEP_DEPTH)
        continue;
      int sub = openat(dirfd(d), name, O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
      if (sub >= 0)
        count += sweep(sub, depth + 1);
    } else if (type == DT_REG && kx_name_is_tmp(name, strlen(name))) {
      if (unlinkat(dirfd(d), name, 0) == 0)
        count++;
    }
  }
  closedir(d);
  return count;
}


/* ---- messages ---------------------------------------------------------------- */
/* The stage's keep_fd: 0 when fd is held for kx_store_release_replaced, -1 when full. */
static int keep_fd(void *ctx, int fd) {
  local_store *ls = ctx;
  pthread_mutex_lock(&ls->held_mu);
  int taken = atomic_load(&ls->defer) && ls->n_held < KX_STORE_HELD_MAX;
  if (taken)
    ls->held[ls->n_held++] = fd;
  pthread_mutex_unlock(&ls->held_mu);
  return taken ? 0 : -1;
}

static void local_defer_release(kx_store *s, int on) {
  local_store *ls = (local_store *)s;
  atomic_store(&ls->defer, on);
}

static void local_reuse_replaced(kx_store *s, int on) {
  local_store *ls = (local_store *)s;
  atomic_store(&ls->reuse, on);
  if (!on)
    kx_recycle_expire(&ls->recycle, 0);
}

/* Closes outside the lock: each close may free a large file's pages. */
static void local_release(kx_store *s) {
  local_store *ls = (local_store *)s;
  int fds[KX_STORE_HELD_MAX];
  pthread_mutex_lock(&ls->held_mu);
  int n = ls->n_held;
  memcpy(fds, ls->held, (size_t)n * sizeof *fds);
  ls->n_held = 0;
  pthread_mutex_unlock(&ls->held_mu);
  for (int i = 0; i < n; i++) close(fds[i]);
  if (atomic_load(&ls->reuse))
    kx_recycle_expire(&ls->recycle, KX_RECYCLE_AGE_NS);
}

static int local_begin(kx_store *s, int overwrite, kx_store_txn **out, kx_error *err) {
  local_store *ls = (local_store *)s;
  local_txn *t = calloc(1, sizeof *t);
  if (!t)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  t->base.store = s;
  kx_stage_init(&t->st, ls->root_fd, overwrite, ls->fsync);
  if (atomic_load(&ls->defer)) {
    t->st.keep_fd = keep_fd;
    t->st.keep_ctx = ls;
  }
  if (atomic_load(&ls->reuse))
    t->st.recycle = &ls->recycle;
  *out = &t->base;
  return 0;
}

static int local_check(kx_store_txn *t, const char *rel, kx_error *err) {
  return kx_stage_check(&((local_txn *)t)->st, rel, err);
}

static int local_open(kx_store_txn *t, const char *rel, kx_store_file **out, kx_error *err) {
  local_file *f = calloc(1, sizeof *f);
  if (!f)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  kx_stage *st = &((local_txn *)t)->st;
  f->fd = kx_stage_open(st, rel, err);
  if (f->fd < 0) {
    free(f);
    return -1;
  }
  f->reused = kx_stage_last_reused(st);
  /* The sink names the file in its io_error messages: a long path is shortened there so the
   * message keeps the reason (the errno text) after it. */
  char shown[KX_SHOWN_MAX];
  kx_name_shown(rel, shown, sizeof shown);
  if (kx_file_sink_init(&f->fs, f->fd, shown, err) < 0) {
    close(f->fd);
    free(f);
    return -1;
  }
  f->base.sink = &f->fs.base;
  *out = &f->base;
  return 0;
}

static int local_finish(kx_store_txn *t, kx_store_file *file, int ok, kx_error *err) {
  (void)t;
  local_file *f = (local_file *)file;
  int rc = ok ? kx_file_sink_flush(&f->fs, err) : -1;
  if (rc == 0 && f->reused && ftruncate(f->fd, (off_t)f->fs.base.bytes) < 0)
    rc = kx_fail(err, KX_E_IO_ERROR, "write %s: truncate failed: %s", f->fs.name, strerror(errno));
  /* close can report a deferred write error (NFS, quota): the file is not complete. */
  if (close(f->fd) < 0 && rc == 0)
    rc = kx_fail(err, KX_E_IO_ERROR, "write %s: close failed: %s", f->fs.name, strerror(errno));
  kx_file_sink_release(&f->fs);
  free(f);
  return rc;
}

static int local_flush(kx_store_file *file, kx_error *err) {
  return kx_file_sink_flush(&((local_file *)file)->fs, err);
}

static int local_commit(kx_store_txn *t, kx_error *err) {
  return kx_stage_commit(&((local_txn *)t)->st, err);
}

static void local_abort(kx_store_txn *t) { kx_stage_abort(&((local_txn *)t)->st); }

static void local_txn_free(kx_store_txn *t) {
  if (!t)
    return;
  kx_stage_free(&((local_txn *)t)->st);
  free(t);
}

/* Only safe while no request is being staged, i.e. at start-up, and while we hold the lock
 * (another daemon on the same root could be staging). */
static int local_recover(kx_store *s, kx_error *err) {
  local_store *ls = (local_store *)s;
  if (!ls->locked)
    return kx_fail(err, KX_E_IO_ERROR,
                   "cannot lock the output root (%s); leftover temporaries are not removed",
                   ls->lock_error);
  int fd = openat(ls->root_fd, ".", O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0)
    return kx_fail(err, KX_E_IO_ERROR, "output root: %s", strerror(errno));
  return sweep(fd, 0);
}

static void local_close(kx_store *s) {
  local_store *ls = (local_store *)s;
  if (!ls)
    return;
  local_release(s);
  kx_recycle_free(&ls->recycle);
  pthread_mutex_destroy(&ls->held_mu);
  close(ls->root_fd); /* releases the lock */
  kx_root_lock_release(&ls->above);
  free(ls);
}

static const kx_store_ops local_ops = {
    .begin = local_begin,
    .check = local_check,
    .open = local_open,
    .finish = local_finish,
    .flush = local_flush,
    .commit = local_commit,
    .abort = local_abort,
    .txn_free = local_txn_free,
    .recover = local_recover,
    .close = local_close,
    .defer_release = local_defer_release,
    .release_replaced = local_release,
    .reuse_replaced = local_reuse_replaced,
    .files_in_parallel = 1, /* one fd (one buffer) per file */
};

int kx_store_local_open(const char *root, int fsync, kx_store **out, kx_error *err) {
  int fd = kx_confine_open_root(root, err);
  if (fd < 0)
    return -1;
  local_store *ls = calloc(1, sizeof *ls);
  if (!ls) {
    close(fd);
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  }
  ls->base.ops = &local_ops;
  ls->root_fd = fd;
  pthread_mutex_init(&ls->held_mu, NULL);
  kx_recycle_init(&ls->recycle, fd);
  ls->fsync = fsync;
  /* The locks live as long as root_fd and the folders above it, i.e. the store. Without
   * locks (ENOLCK on some NFS) the root is usable, but never swept. */
  int held = kx_root_lock_take(fd, root, &ls->above, ls->lock_error, sizeof ls->lock_error, err);
  if (held < 0) {
    close(fd);
    free(ls);
    return -1;
  }
  ls->locked = held;
  *out = &ls->base;
  return 0;
}

int kx_store_local_root_fd(const kx_store *s) { return ((const local_store *)s)->root_fd; }
