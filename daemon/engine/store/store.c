/* The storage interface's calls, dispatched to the store's operations; see store.h. */
#include "store/store.h"

#include <stdio.h>

int kx_store_begin(kx_store *s, int overwrite, kx_store_txn **out, kx_error *err) {
  *out = NULL;
  return s->ops->begin(s, overwrite, out, err);
}

int kx_store_check(kx_store_txn *t, const char *rel, kx_error *err) {
  return t->store->ops->check(t, rel, err);
}

int kx_store_open(kx_store_txn *t, const char *rel, kx_store_file **out, kx_error *err) {
  *out = NULL;
  return t->store->ops->open(t, rel, out, err);
}

kx_sink *kx_store_sink(kx_store_file *f) { return f->sink; }

int kx_store_files_in_parallel(const kx_store *s) { return s->ops->files_in_parallel; }
uint64_t kx_store_file_buffer_bytes(const kx_store *s) { return s->ops->file_buffer_bytes; }

int kx_store_finish(kx_store_txn *t, kx_store_file *f, int ok, kx_error *err) {
  return t->store->ops->finish(t, f, ok, err);
}

int kx_store_flush(kx_store_txn *t, kx_store_file *f, kx_error *err) {
  return t->store->ops->flush != NULL ? t->store->ops->flush(f, err) : 0;
}

int kx_store_commit(kx_store_txn *t, kx_error *err) { return t->store->ops->commit(t, err); }

void kx_store_abort(kx_store_txn *t) { t->store->ops->abort(t); }

void kx_store_txn_free(kx_store_txn *t) {
  if (t)
    t->store->ops->txn_free(t);
}

int kx_store_recover(kx_store *s, kx_error *err) { return s->ops->recover(s, err); }

int kx_store_hold(kx_store *s, kx_error *err) {
  return s->ops->hold != NULL ? s->ops->hold(s, err) : 0;
}

void kx_store_close(kx_store *s) {
  if (s)
    s->ops->close(s);
}

int kx_store_uri(const kx_store *s, const char *rel, char *out, size_t cap) {
  if (s->ops->uri != NULL)
    return s->ops->uri(s, rel, out, cap);
  int n = snprintf(out, cap, "%s", rel);
  return n < 0 || (size_t)n >= cap ? -1 : n;
}

void kx_store_defer_release(kx_store *s, int on) {
  if (s->ops->defer_release != NULL)
    s->ops->defer_release(s, on);
}

void kx_store_reuse_replaced(kx_store *s, int on) {
  if (s->ops->reuse_replaced != NULL)
    s->ops->reuse_replaced(s, on);
}

void kx_store_release_replaced(kx_store *s) {
  if (s->ops->release_replaced != NULL)
    s->ops->release_replaced(s);
}
