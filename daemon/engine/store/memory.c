/* The memory store: committed files kept as byte strings, for tests and in-process callers.
 * A transaction's files live in its own list until commit moves them in; commit checks the
 * targets again under the store's lock, so two transactions never both create one name. */
#include <pthread.h>
#include <stdlib.h>
#include <string.h>

#include "store/path.h"
#include "store/store.h"

typedef struct mem_entry {
  char *rel;
  uint8_t *data;
  size_t len;
} mem_entry;

typedef struct mem_store {
  kx_store base;
  pthread_mutex_t lock;
  int n, cap;
  mem_entry *files;
} mem_store;

typedef struct mem_file {
  kx_store_file base;
  kx_mem_sink ms;
  char *rel;
  int ok;
} mem_file;

typedef struct mem_txn {
  kx_store_txn base;
  int overwrite;
  int n, cap;
  mem_file **files;
} mem_txn;

static int find(const mem_store *s, const char *rel) {
  for (int i = 0; i < s->n; i++)
    if (strcmp(s->files[i].rel, rel) == 0)
      return i;
  return -1;
}

static int mem_begin(kx_store *s, int overwrite, kx_store_txn **out, kx_error *err) {
  mem_txn *t = calloc(1, sizeof *t);
  if (!t)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  t->base.store = s;
  t->overwrite = overwrite;
  *out = &t->base;
  return 0;
}

static int exists_fail(kx_error *err, const char *rel) {
  return kx_fail(err, KX_E_EXISTS, "output: '" KX_PATH_FMT "' already exists", KX_PATH_ARG(rel));
}

static int mem_check(kx_store_txn *tx, const char *rel, kx_error *err) {
  mem_txn *t = (mem_txn *)tx;
  mem_store *s = (mem_store *)tx->store;
  pthread_mutex_lock(&s->lock);
  int there = find(s, rel) >= 0;
  pthread_mutex_unlock(&s->lock);
  return there && !t->overwrite ? exists_fail(err, rel) : 0;
}

static int mem_open(kx_store_txn *tx, const char *rel, kx_store_file **out, kx_error *err) {
  mem_txn *t = (mem_txn *)tx;
  if (t->n == t->cap) {
    int cap = t->cap ? t->cap * 2 : 8;
    void *p = realloc(t->files, (size_t)cap * sizeof *t->files);
    if (!p)
      return kx_fail(err, KX_E_INTERNAL, "out of memory");
    t->files = p;
    t->cap = cap;
  }
  mem_file *f = calloc(1, sizeof *f);
  if (!f || !(f->rel = strdup(rel))) {
    free(f);
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  }
  kx_mem_sink_init(&f->ms);
  f->base.sink = &f->ms.base;
  t->files[t->n++] = f;
  *out = &f->base;
  return 0;
}

static int mem_finish(kx_store_txn *tx, kx_store_file *file, int ok, kx_error *err) {
  (void)tx;
  (void)err;
  ((mem_file *)file)->ok = ok; /* the transaction keeps the file until commit or abort */
  return ok ? 0 : -1;
}

static void drop_files(mem_txn *t) {
  for (int i = 0; i < t->n; i++) {
    kx_mem_sink_release(&t->files[i]->ms);
    free(t->files[i]->rel);
    free(t->files[i]);
  }
  t->n = 0;
}

static int mem_commit(kx_store_txn *tx, kx_error *err) {
  mem_txn *t = (mem_txn *)tx;
  mem_store *s = (mem_store *)tx->store;
  int rc = 0;
  pthread_mutex_lock(&s->lock);
  for (int i = 0; i < t->n && rc == 0; i++) {
    if (!t->files[i]->ok)
      rc = kx_fail(err, KX_E_INTERNAL, "output: '%s' was not finished", t->files[i]->rel);
    else if (!t->overwrite && find(s, t->files[i]->rel) >= 0)
      rc = exists_fail(err, t->files[i]->rel);
  }
  if (rc == 0 && s->n + t->n > s->cap) {
    int cap = (s->n + t->n) * 2;
    void *p = realloc(s->files, (size_t)cap * sizeof *s->files);
    if (!p)
      rc = kx_fail(err, KX_E_INTERNAL, "out of memory");
    else {
      s->files = p;
      s->cap = cap;
    }
  }
  for (int i = 0; i < t->n && rc == 0; i++) {
    mem_file *f = t->files[i];
    int at = find(s, f->rel);
    mem_entry e = {.rel = f->rel, .data = f->ms.data, .len = f->ms.len};
    if (!e.data)
      e.data = malloc(1); /* an empty file is there, with no bytes */
    if (at >= 0) {
      free(s->files[at].rel);
      free(s->files[at].data);
      s->files[at] = e;
    } else {
      s->files[s->n++] = e;
    }
    f->rel = NULL;
    f->ms.data = NULL; /* now the store's */
  }
  pthread_mutex_unlock(&s->lock);
  drop_files(t);
  return rc;
}

static void mem_abort(kx_store_txn *tx) { drop_files((mem_txn *)tx); }

static void mem_txn_free(kx_store_txn *tx) {
  mem_txn *t = (mem_txn *)tx;
  drop_files(t);
  free(t->files);
  free(t);
}

static int mem_recover(kx_store *s, kx_error *err) {
  (void)s;
  (void)err;
  return 0; /* nothing outlives the process */
}

static void mem_close(kx_store *st) {
  mem_store *s = (mem_store *)st;
  if (!s)
    return;
  for (int i = 0; i < s->n; i++) {
    free(s->files[i].rel);
    free(s->files[i].data);
  }
  free(s->files);
  pthread_mutex_destroy(&s->lock);
  free(s);
}

static const kx_store_ops mem_ops = {
    .begin = mem_begin,
    .check = mem_check,
    .open = mem_open,
    .finish = mem_finish,
    .commit = mem_commit,
    .abort = mem_abort,
    .txn_free = mem_txn_free,
    .recover = mem_recover,
    .close = mem_close,
    .files_in_parallel = 1, /* one fd (one buffer) per file */
};

int kx_store_memory_new(kx_store **out, kx_error *err) {
  mem_store *s = calloc(1, sizeof *s);
  if (!s)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  s->base.ops = &mem_ops;
  pthread_mutex_init(&s->lock, NULL);
  *out = &s->base;
  return 0;
}

const uint8_t *kx_store_memory_get(const kx_store *st, const char *rel, size_t *len) {
  mem_store *s = (mem_store *)st;
  pthread_mutex_lock(&s->lock);
  int at = find(s, rel);
  const uint8_t *p = at >= 0 ? s->files[at].data : NULL;
  if (len)
    *len = at >= 0 ? s->files[at].len : 0;
  pthread_mutex_unlock(&s->lock);
  return p;
}

int kx_store_memory_count(const kx_store *st) {
  mem_store *s = (mem_store *)st;
  pthread_mutex_lock(&s->lock);
  int n = s->n;
  pthread_mutex_unlock(&s->lock);
  return n;
}
