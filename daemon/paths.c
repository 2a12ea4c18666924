/* Output naming (Kimodo's stem rule), confinement in the output root, and all-or-nothing
 * staging: every file of a request is written to a temporary beside its target and renamed
 * into place at commit.
 *
 * Confinement: every folder is resolved from the root fd with openat2(RESOLVE_BENEATH), one
 * prefix at a time, so a symbolic link that stays inside the root is followed and one that
 * leaves it (or is absolute) fails; without openat2 each component is opened with O_NOFOLLOW
 * and every link is refused. Files are only ever touched through a confined folder fd and a
 * single name, and final names are never followed (fstatat/renameat act on the link). */
#include "paths.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <linux/openat2.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <unistd.h>

#define KX_NAME_BYTES 255 /* NAME_MAX on Linux file systems */
#define KX_SWEEP_DEPTH 64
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
static atomic_int kx_no_openat2;
/* KX_PATHS_*: what kx_paths_test_fallback pretends the file system lacks. */
static atomic_int kx_test_fallback;

static const char *const kx_strip_exts[] = {".npz", ".bvh", ".csv"};

/* Paths in messages are cut so the message keeps its end; the cut backs off to a character
 * boundary so a UTF-8 name does not end the message in half a character. */
#define KX_SHOW_MAX 160
#define SHOWN "%.*s%s"
#define SHOW(p) show_len(p, KX_SHOW_MAX), (p), (strlen(p) > KX_SHOW_MAX ? "..." : "")

/* Bytes of s to print when at most max fit: never ends inside a UTF-8 sequence. */
static int show_len(const char *s, size_t max) {
  size_t n = strlen(s);
  if (n <= max) return (int)n;
  n = max;
  while (n > 0 && ((unsigned char)s[n] & 0xC0) == 0x80) n--;
  return (int)n;
}

static int is_dot_name(const char *p, size_t n) {
  return (n == 1 && p[0] == '.') || (n == 2 && p[0] == '.' && p[1] == '.');
}

static int has_tmp_prefix(const char *p, size_t n) {
  size_t k = sizeof KX_TMP_PREFIX - 1;
  return n >= k && memcmp(p, KX_TMP_PREFIX, k) == 0;
}

/* ---- naming ------------------------------------------------------------ */

int kx_paths_clean_stem(const char *stem, char *clean, size_t clean_cap, char *base,
                        size_t base_cap, kx_error *err) {
  if (!stem || !*stem) return kx_fail(err, KX_E_BAD_PATH, "output: must not be empty");
  size_t len = strlen(stem);
  if (len >= KX_STEM_MAX)
    return kx_fail(err, KX_E_BAD_PATH, "output: %zu bytes long, at most %d", len,
                   KX_STEM_MAX - 1);
  for (size_t i = 0; i < len; i++) {
    unsigned char c = (unsigned char)stem[i];
    if (c < 0x20 || c == 0x7f)
      return kx_fail(err, KX_E_BAD_PATH, "output: control character 0x%02x at byte %zu", c, i);
    /* A backslash is a separator for Windows clients; refusing it avoids a name that means
     * one folder here and two there. */
    if (c == '\\')
      return kx_fail(err, KX_E_BAD_PATH,
                     "output: backslash at byte %zu; folders are separated by '/'", i);
  }
  if (stem[0] == '/')
    return kx_fail(err, KX_E_BAD_PATH,
                   "output: '" SHOWN "' is absolute; it must be relative to the output root",
                   SHOW(stem));

  char buf[KX_STEM_MAX];
  memcpy(buf, stem, len + 1);
  const char *stripped = NULL;
  for (size_t i = 0; i < sizeof kx_strip_exts / sizeof kx_strip_exts[0]; i++) {
    size_t k = strlen(kx_strip_exts[i]);
    if (len >= k && strcmp(buf + len - k, kx_strip_exts[i]) == 0) {
      len -= k;
      buf[len] = '\0';
      stripped = kx_strip_exts[i];
      break;
    }
  }
  if (len == 0)
    return kx_fail(err, KX_E_BAD_PATH, "output: '%s' is empty once '%s' is removed", stem,
                   stripped);

  const char *p = buf, *last = buf;
  size_t last_len = 0;
  for (;;) {
    const char *slash = strchr(p, '/');
    size_t n = slash ? (size_t)(slash - p) : strlen(p);
    if (n == 0) {
      if (slash)
        return kx_fail(err, KX_E_BAD_PATH, "output: '" SHOWN "' has an empty component ('//')",
                       SHOW(stem));
      if (stripped)
        return kx_fail(err, KX_E_BAD_PATH,
                       "output: '" SHOWN "' has an empty last component once '%s' is removed",
                       SHOW(stem), stripped);
      return kx_fail(err, KX_E_BAD_PATH, "output: '" SHOWN "' ends with '/'", SHOW(stem));
    }
    if (is_dot_name(p, n))
      return kx_fail(err, KX_E_BAD_PATH, "output: '" SHOWN "' has a '%.*s' component",
                     SHOW(stem), (int)n, p);
    if (n > KX_NAME_BYTES)
      return kx_fail(err, KX_E_BAD_PATH, "output: a component is %zu bytes long, at most %d", n,
                     KX_NAME_BYTES);
    /* The start-up sweep deletes such names, so a client must not be able to pick them. */
    if (has_tmp_prefix(p, n))
      return kx_fail(err, KX_E_BAD_PATH,
                     "output: '" SHOWN "' uses the reserved prefix '" KX_TMP_PREFIX "'",
                     SHOW(stem));
    if (!slash) {
      last = p;
      last_len = n;
      break;
    }
    p = slash + 1;
  }
  if (!clean || len + 1 > clean_cap || !base || last_len + 1 > base_cap)
    return kx_fail(err, KX_E_BAD_PATH, "output: too long");
  memcpy(clean, buf, len + 1);
  memcpy(base, last, last_len);
  base[last_len] = '\0';
  return 0;
}

int kx_paths_output(const char *clean_stem, const char *base, int n_samples, int sample,
                    const kx_format_desc *fmt, char *out, size_t cap, kx_error *err) {
  if (!out || cap == 0 || !fmt || n_samples < 1 || sample < 0 || sample >= n_samples)
    return kx_fail(err, KX_E_INTERNAL, "output: sample %d of %d", sample, n_samples);
  int n;
  if (n_samples == 1)
    n = snprintf(out, cap, "%s%s", clean_stem, fmt->single_suffix);
  else if (fmt->multi_prefix)
    n = snprintf(out, cap, "%s/%s%02d%s", clean_stem, fmt->multi_prefix, sample,
                 fmt->multi_ext);
  else
    n = snprintf(out, cap, "%s/%s_%02d%s", clean_stem, base, sample, fmt->multi_ext);
  if (n < 0 || (size_t)n >= cap || n >= KX_PATH_MAX)
    return kx_fail(err, KX_E_BAD_PATH, "output: the path for '" SHOWN "' would be too long",
                   SHOW(clean_stem));
  const char *slash = strrchr(out, '/');
  const char *name = slash ? slash + 1 : out;
  if (strlen(name) > KX_NAME_BYTES)
    return kx_fail(err, KX_E_BAD_PATH,
                   "output: file name '%.*s...' would be longer than %d bytes",
                   show_len(name, 60), name, KX_NAME_BYTES);
  return 0;
}

static int cmp_str_ptr(const void *a, const void *b) {
  return strcmp(*(const char *const *)a, *(const char *const *)b);
}

int kx_paths_check_unique(const char *const *paths, int n, kx_error *err) {
  if (n < 2) return 0;
  const char **sorted = malloc((size_t)n * sizeof *sorted);
  if (!sorted) return kx_fail(err, KX_E_INTERNAL, "out of memory");
  memcpy(sorted, paths, (size_t)n * sizeof *sorted);
  qsort(sorted, (size_t)n, sizeof *sorted, cmp_str_ptr);
  int rc = 0;
  for (int i = 1; i < n; i++) {
    if (strcmp(sorted[i - 1], sorted[i]) == 0) {
      rc = kx_fail(err, KX_E_BAD_PATH,
                   "output: two files of this request would both be written to '" SHOWN "'",
                   SHOW(sorted[i]));
      break;
    }
  }
  free(sorted);
  return rc;
}

/* ---- confinement --------------------------------------------------------- */

static int open_beneath(int root_fd, const char *dir) {
  struct open_how how = {
      .flags = O_RDONLY | O_DIRECTORY | O_CLOEXEC,
      .resolve = RESOLVE_BENEATH | RESOLVE_NO_MAGICLINKS,
  };
  for (int i = 0; i < 8; i++) {
    long fd = syscall(SYS_openat2, root_fd, dir, &how, sizeof how);
    if (fd >= 0) return (int)fd;
    /* EAGAIN: the kernel saw a concurrent rename and could not prove confinement. */
    if (errno != EAGAIN && errno != EINTR) return -errno;
  }
  return -EAGAIN;
}

/* Folder `name` (one component) in dfd, never through a symbolic link (-ELOOP for one). */
static int open_component(int dfd, const char *name) {
  int fd = openat(dfd, name, O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
  if (fd >= 0) return fd;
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
  if (fd < 0) return -errno;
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
      int next = open_component(fd, comp);
      close(fd);
      if (next < 0) return next;
      fd = next;
    }
    p = *slash ? slash + 1 : slash;
  }
  return fd;
}

static int have_openat2(void) {
  return !atomic_load_explicit(&kx_no_openat2, memory_order_relaxed);
}

/* Returns a directory fd or -errno. */
static int resolve_dir(int root_fd, const char *dir, int walk) {
  const char *d = *dir ? dir : ".";
  if (!walk && have_openat2()) {
    int fd = open_beneath(root_fd, d);
    /* ENOSYS: kernel before 5.6; EPERM: seccomp filters of older container runtimes. */
    if (fd != -ENOSYS && fd != -EPERM) return fd;
    atomic_store_explicit(&kx_no_openat2, 1, memory_order_relaxed);
  }
  return walk_beneath(root_fd, dir);
}

static int dir_fail(kx_error *err, const char *dir, int e) {
  switch (e) {
  case EXDEV:
    return kx_fail(err, KX_E_BAD_PATH,
                   "output: '" SHOWN "' leaves the output root through a symbolic link",
                   SHOW(dir));
  case ELOOP:
    return kx_fail(err, KX_E_BAD_PATH,
                   "output: '" SHOWN "' goes through a symbolic link that is not followed here",
                   SHOW(dir));
  case ENOTDIR:
    return kx_fail(err, KX_E_BAD_PATH, "output: '" SHOWN "' exists and is not a folder",
                   SHOW(dir));
  case ENAMETOOLONG:
    return kx_fail(err, KX_E_BAD_PATH, "output: '" SHOWN "' is too long", SHOW(dir));
  default:
    return kx_fail(err, KX_E_IO_ERROR, "output: folder '" SHOWN "': %s", SHOW(dir),
                   strerror(e));
  }
}

int kx_paths_open_dir(int root_fd, const char *dir, int walk, kx_error *err) {
  int fd = resolve_dir(root_fd, dir ? dir : "", walk);
  if (fd < 0) return dir_fail(err, dir ? dir : "", -fd);
  return fd;
}

int kx_paths_open_root(const char *root, kx_error *err) {
  if (!root || !*root) return kx_fail(err, KX_E_IO_ERROR, "output root: empty path");
  size_t len = strlen(root);
  if (len >= KX_PATH_MAX) return kx_fail(err, KX_E_IO_ERROR, "output root: path too long");
  char buf[KX_PATH_MAX];
  memcpy(buf, root, len + 1);
  int mkdir_errno = 0;
  for (size_t i = 1; i <= len; i++) {
    if (buf[i] != '/' && buf[i] != '\0') continue;
    char c = buf[i];
    buf[i] = '\0';
    if (mkdir(buf, 0755) < 0 && errno != EEXIST && !mkdir_errno) mkdir_errno = errno;
    buf[i] = c;
  }
  int fd = open(root, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) {
    int e = (errno == ENOENT && mkdir_errno) ? mkdir_errno : errno;
    return kx_fail(err, KX_E_IO_ERROR, "output root '" SHOWN "': %s", SHOW(root), strerror(e));
  }
  return fd;
}

/* ---- staging ------------------------------------------------------------- */

void kx_stage_init(kx_stage *st, int root_fd, int overwrite, int do_fsync) {
  memset(st, 0, sizeof *st);
  st->root_fd = root_fd;
  st->overwrite = overwrite;
  st->fsync = do_fsync;
  st->dir_fd = -1;
}

static void cache_drop(kx_stage *st) {
  if (st->dir_fd >= 0) close(st->dir_fd);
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

/* Defensive: rel comes from kx_paths_output, but the stage never trusts it. The folder
 * part must leave room for a temporary's name beside the target. */
static int check_rel(const char *rel, kx_error *err) {
  size_t len = rel ? strlen(rel) : 0;
  if (len == 0 || rel[0] == '/' || len >= KX_PATH_MAX)
    return kx_fail(err, KX_E_BAD_PATH, "output: '" SHOWN "' is not a relative path",
                   SHOW(rel ? rel : ""));
  const char *p = rel;
  for (;;) {
    const char *slash = strchrnul(p, '/');
    size_t n = (size_t)(slash - p);
    if (n == 0 || is_dot_name(p, n) || n > KX_NAME_BYTES)
      return kx_fail(err, KX_E_BAD_PATH, "output: '" SHOWN "' has a bad component", SHOW(rel));
    if (!*slash) break;
    p = slash + 1;
  }
  size_t dlen = p == rel ? 0 : (size_t)(p - 1 - rel);
  if (dlen + 1 + KX_NAME_BYTES >= KX_PATH_MAX)
    return kx_fail(err, KX_E_BAD_PATH, "output: '" SHOWN "' is too long", SHOW(rel));
  return 0;
}

/* Length of the folder part of rel (0 at the root). */
static size_t dir_len_of(const char *rel) {
  const char *slash = strrchr(rel, '/');
  return slash ? (size_t)(slash - rel) : 0;
}

static const char *name_of(const char *rel) {
  const char *slash = strrchr(rel, '/');
  return slash ? slash + 1 : rel;
}

static void dir_copy(char out[KX_PATH_MAX], const char *rel) {
  size_t n = dir_len_of(rel);
  memcpy(out, rel, n);
  out[n] = '\0';
}

static int record_dir(kx_stage *st, const char *dir) {
  if (st->n_dirs == st->cap_dirs) {
    int cap = st->cap_dirs ? st->cap_dirs * 2 : 4;
    void *p = realloc(st->dirs, (size_t)cap * sizeof *st->dirs);
    if (!p) return -1;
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
  int whole = resolve_dir(st->root_fd, prefix, 0);
  if (whole >= 0) return whole;
  /* With openat2 each prefix is resolved from the root, so links that stay inside are
   * followed; without it every link is refused, so one step from the parent is the same. */
  int from_root = have_openat2();
  int parent = openat(st->root_fd, ".", O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (parent < 0) return dir_fail(err, "", errno);
  size_t pos = 0;
  while (pos < dir_len) {
    size_t end = pos;
    while (end < dir_len && rel[end] != '/') end++;
    memcpy(prefix, rel, end);
    prefix[end] = '\0';
    const char *name = prefix + pos;
    int fd = -ENOENT;
    for (int attempt = 0; attempt < KX_RETRIES && fd == -ENOENT; attempt++) {
      fd = from_root ? resolve_dir(st->root_fd, prefix, 0) : open_component(parent, name);
      if (fd != -ENOENT) break;
      struct stat sb;
      if (fstatat(parent, name, &sb, AT_SYMLINK_NOFOLLOW) == 0) {
        if (S_ISLNK(sb.st_mode)) {
          close(parent);
          return kx_fail(err, KX_E_BAD_PATH,
                         "output: '" SHOWN "' is a symbolic link that leads nowhere",
                         SHOW(prefix));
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
    if (fd < 0) return dir_fail(err, prefix, -fd);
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
  size_t dlen = dir_len_of(rel);
  if (fresh) *fresh = 0;
  if (cache_is(st, rel, dlen) && st->dir_fd >= 0) return st->dir_fd;
  char dir[KX_PATH_MAX];
  dir_copy(dir, rel);
  int fd = resolve_dir(st->root_fd, dir, 0);
  if (fd < 0) {
    cache_drop(st);
    return fd;
  }
  cache_set(st, rel, dlen, fd);
  if (fresh) *fresh = 1;
  return fd;
}

/* Checks rel and finds (create=0) or makes (create=1) its folder: an fd owned by the stage,
 * KX_WALK_MISSING (create=0: a folder on the way does not exist), KX_WALK_VANISHED, or -1
 * with *err set. */
static int stage_folder(kx_stage *st, const char *rel, int create, kx_error *err) {
  if (check_rel(rel, err) < 0) return -1;
  size_t dlen = dir_len_of(rel);
  if (cache_is(st, rel, dlen) && (st->dir_fd >= 0 || !create)) return st->dir_fd;
  int fd = walk_dirs(st, rel, dlen, create, err);
  if (fd >= 0 || fd == KX_WALK_MISSING) cache_set(st, rel, dlen, fd);
  return fd;
}

int kx_stage_check(kx_stage *st, const char *rel, kx_error *err) {
  int dfd = stage_folder(st, rel, 0, err);
  if (dfd == KX_WALK_MISSING) return 0;
  if (dfd < 0) return -1;
  struct stat sb;
  if (fstatat(dfd, name_of(rel), &sb, AT_SYMLINK_NOFOLLOW) == 0) {
    /* Overwriting would not help, so this is bad_path rather than exists. */
    if (S_ISDIR(sb.st_mode))
      return kx_fail(err, KX_E_BAD_PATH, "output: '" SHOWN "' is a folder", SHOW(rel));
    if (!st->overwrite)
      return kx_fail(err, KX_E_EXISTS, "output: '" SHOWN "' already exists", SHOW(rel));
    return 0;
  }
  if (errno == ENOENT) return 0;
  return kx_fail(err, KX_E_IO_ERROR, "output: '" SHOWN "': %s", SHOW(rel), strerror(errno));
}

/* "<prefix><pid>-<counter>-<name>", the name cut so the whole stays a valid file name. */
static void tmp_name(char out[KX_NAME_BYTES + 1], const char *name) {
  uint_fast64_t n = atomic_fetch_add(&kx_tmp_counter, 1);
  int k = snprintf(out, KX_NAME_BYTES + 1, KX_TMP_PREFIX "%ld-%llu-", (long)getpid(),
                   (unsigned long long)n);
  snprintf(out + k, (size_t)(KX_NAME_BYTES + 1 - k), "%s", name);
}

int kx_stage_open(kx_stage *st, const char *rel, kx_error *err) {
  if (st->n_files == st->cap_files) {
    int cap = st->cap_files ? st->cap_files * 2 : 8;
    void *p = realloc(st->files, (size_t)cap * sizeof *st->files);
    if (!p) return kx_fail(err, KX_E_INTERNAL, "out of memory");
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
    if (dfd < 0) return -1;
    int fd = -1;
    for (int i = 0; i < 16; i++) {
      tmp_name(tmp, name_of(rel));
      fd = openat(dfd, tmp, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC | O_NOFOLLOW, 0644);
      if (fd >= 0 || errno != EEXIST) break;
    }
    e = errno;
    if (fd >= 0) {
      size_t dlen = dir_len_of(rel);
      kx_staged_file *f = &st->files[st->n_files++];
      snprintf(f->rel, sizeof f->rel, "%s", rel);
      snprintf(f->tmp, sizeof f->tmp, "%.*s%s%s", (int)dlen, rel, dlen ? "/" : "", tmp);
      f->committed = KX_STAGED;
      return fd;
    }
    if (e != ENOENT) break;
    cache_drop(st);
  }
  return kx_fail(err, KX_E_IO_ERROR, "output: temporary for '" SHOWN "': %s", SHOW(rel),
                 strerror(e));
}

static int place_fail(kx_error *err, const kx_staged_file *f, int e) {
  if (e == EEXIST || e == ENOTEMPTY)
    return kx_fail(err, KX_E_EXISTS, "output: '" SHOWN "' already exists", SHOW(f->rel));
  if (e == EISDIR)
    return kx_fail(err, KX_E_BAD_PATH, "output: '" SHOWN "' is a folder", SHOW(f->rel));
  return kx_fail(err, KX_E_IO_ERROR, "output: '" SHOWN "': %s", SHOW(f->rel), strerror(e));
}

/* No-replace rename; file systems without RENAME_NOREPLACE get link+unlink, which refuses
 * an existing name just as atomically. Returns 0 or -errno. */
static int rename_noreplace(int dfd, const char *tmp, const char *name) {
  if (renameat2(dfd, tmp, dfd, name, RENAME_NOREPLACE) == 0) return 0;
  if (errno != EINVAL && errno != ENOSYS) return -errno;
  if (linkat(dfd, tmp, dfd, name, 0) < 0) return -errno;
  unlinkat(dfd, tmp, 0);
  return 0;
}

void kx_paths_test_fallback(int mode) {
  atomic_store(&kx_test_fallback, mode);
}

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
  if (e == 0 || e == ENOENT || e == EEXIST) return -e;
  /* No hard links here (EPERM, EOPNOTSUPP, EMLINK, ...). The name is new (pid and
   * counter), so this rename replaces nothing. */
  tmp_name(backup, name);
  if (renameat(dfd, name, dfd, backup) < 0) return -errno;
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
  const char *name = name_of(f->rel), *tmp = name_of(f->tmp);
  char backup[KX_NAME_BYTES + 1];
  int r = set_aside(dfd, name, backup);
  if (r == -ENOENT) { /* nothing there (any more) */
    r = rename_noreplace(dfd, tmp, name);
    if (r == 0) f->committed = KX_PLACED;
    return r == 0 ? 0 : r == -EEXIST ? 1 : place_fail(err, f, -r);
  }
  if (r < 0) return place_fail(err, f, -r);
  if (renameat(dfd, tmp, dfd, name) < 0) {
    int e = errno;
    /* A link is simply dropped (renaming it onto its twin would do nothing). */
    if (r == 0) unlinkat(dfd, backup, 0);
    else renameat(dfd, backup, dfd, name);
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
    return dir_fail(err, dir, -dfd);
  }
  const char *name = name_of(f->rel), *tmp = name_of(f->tmp);
  if (!st->overwrite) {
    int r = rename_noreplace(dfd, tmp, name);
    if (r < 0) return place_fail(err, f, -r);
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
        if (r != -EEXIST) return place_fail(err, f, -r);
        continue;
      }
    }
    int r = place_backed_up(dfd, f, err);
    if (r <= 0) return r;
  }
  return place_fail(err, f, EAGAIN); /* the target kept appearing and disappearing */
}

/* Takes back what a failed commit placed, newest first. */
static void undo_placed(kx_stage *st) {
  for (int i = st->n_files - 1; i >= 0; i--) {
    kx_staged_file *f = &st->files[i];
    if (f->committed == KX_STAGED || f->committed == KX_UNDONE) continue;
    int dfd = cache_resolve(st, f->rel, NULL);
    if (dfd < 0) continue;
    const char *name = name_of(f->rel), *tmp = name_of(f->tmp);
    if (f->committed == KX_EXCHANGED) {
      /* The old file goes back; ours returns to the temporary name, removed by abort.
       * If that fails both stay: ours complete, the old one a temporary for the sweep. */
      if (renameat2(dfd, tmp, dfd, name, RENAME_EXCHANGE) == 0) f->committed = KX_STAGED;
    } else if (f->committed == KX_BACKED_UP) {
      /* The backup goes back over ours; if that fails both stay, as above. */
      if (renameat(dfd, tmp, dfd, name) == 0) f->committed = KX_UNDONE;
    } else {
      unlinkat(dfd, name, 0); /* nothing was there before */
      f->committed = KX_UNDONE;
    }
  }
}

static int fsync_at(int dfd, const char *name) {
  int fd = openat(dfd, name, O_RDONLY | O_NOFOLLOW | O_CLOEXEC);
  if (fd < 0) return -errno;
  int r = fsync(fd) < 0 ? -errno : 0;
  close(fd);
  return r;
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
      int r = dfd < 0 ? dfd : fsync_at(dfd, name_of(f->tmp));
      if (r < 0) {
        kx_fail(err, KX_E_IO_ERROR, "output: '" SHOWN "': fsync: %s", SHOW(f->rel),
                strerror(-r));
        goto fail;
      }
    }
  }
  for (i = 0; i < st->n_files; i++)
    if (place_one(st, &st->files[i], err) < 0) goto fail;
  /* Every file is in place: drop the old versions the exchanges set aside, and fsync each
   * folder once (when the folder changes from the file before; the first always counts). */
  for (i = 0; i < st->n_files; i++) {
    kx_staged_file *f = &st->files[i];
    int fresh = 0;
    int dfd = cache_resolve(st, f->rel, &fresh);
    if (dfd < 0) continue;
    if (f->committed == KX_EXCHANGED || f->committed == KX_BACKED_UP) {
      unlinkat(dfd, name_of(f->tmp), 0);
      f->committed = KX_PLACED;
    }
    if (st->fsync && (fresh || i == 0)) fsync(dfd);
  }
  if (st->fsync) {
    for (i = 0; i < st->n_dirs; i++) {
      char parent[KX_PATH_MAX];
      dir_copy(parent, st->dirs[i]);
      int dfd = resolve_dir(st->root_fd, parent, 0);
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
    if (f->committed != KX_STAGED) continue;
    int dfd = cache_resolve(st, f->rel, NULL);
    if (dfd >= 0) unlinkat(dfd, name_of(f->tmp), 0);
  }
  cache_drop(st); /* its folder may be one of those removed below */
  /* Newest first, so children go before parents; a folder someone else filled meanwhile
   * stays (ENOTEMPTY). */
  for (int i = st->n_dirs - 1; i >= 0; i--) {
    char parent[KX_PATH_MAX];
    dir_copy(parent, st->dirs[i]);
    int dfd = resolve_dir(st->root_fd, parent, 0);
    if (dfd < 0) continue;
    unlinkat(dfd, name_of(st->dirs[i]), AT_REMOVEDIR);
    close(dfd);
  }
  st->n_files = 0;
  st->n_dirs = 0;
}

/* ---- start-up sweep -------------------------------------------------------- */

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
    if (is_dot_name(name, strlen(name))) continue;
    unsigned char type = e->d_type;
    if (type == DT_UNKNOWN) {
      struct stat sb;
      if (fstatat(dirfd(d), name, &sb, AT_SYMLINK_NOFOLLOW) < 0) continue;
      type = S_ISDIR(sb.st_mode) ? DT_DIR : S_ISREG(sb.st_mode) ? DT_REG : DT_LNK;
    }
    if (type == DT_DIR) {
      if (depth >= KX_SWEEP_DEPTH) continue;
      int sub = openat(dirfd(d), name, O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
      if (sub >= 0) count += sweep(sub, depth + 1);
    } else if (type == DT_REG && has_tmp_prefix(name, strlen(name))) {
      if (unlinkat(dirfd(d), name, 0) == 0) count++;
    }
  }
  closedir(d);
  return count;
}

/* Only safe while no request is being staged, i.e. at start-up. */
int kx_paths_remove_temporaries(int root_fd) {
  int fd = openat(root_fd, ".", O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return -1;
  return sweep(fd, 0);
}

/* ---- messages ---------------------------------------------------------------- */

void kx_paths_shown(const char *rel, char *out, size_t cap) {
  if (cap == 0) return;
  size_t n = strlen(rel);
  if (n < cap || cap < 16) {
    snprintf(out, cap, "%.*s", show_len(rel, cap - 1), rel);
    return;
  }
  /* head ... tail: the tail keeps the file name, the head where it is */
  size_t room = cap - 4, tail = room / 3;
  int head = show_len(rel, room - tail);
  const char *t = rel + n - tail;
  while (*t && ((unsigned char)*t & 0xC0) == 0x80) t++;
  snprintf(out, cap, "%.*s...%s", head, rel, t);
}
