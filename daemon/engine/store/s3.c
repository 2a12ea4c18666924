/* The S3 store: a request's files as multipart uploads that are completed together at
 * commit; see store.h for what a reader sees and when. */
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <libxml/parser.h>

#include "store/key_stripes.h"
#include "store/path.h"
#include "store/s3_http.h"
#include "store/s3_lock.h"
#include "store/s3_sign.h"
#include "store/store.h"

/* Parts are sent as the file grows; S3's smallest part but the last is 5 MiB. */
#define PART_BYTES (8u << 20)

typedef struct s3_store {
  kx_store base;
  pthread_mutex_t lock;      /* cfg.cred and the idle handles */
  kx_key_stripes committing; /* the keys of the commits under way */
  pthread_mutex_t hold_mu;   /* lease, hold_wanted */
  int hold_wanted;           /* kx_store_hold was called: transactions need the lease */
  kx_s3_lock *lease;         /* NULL until taken */
  kx_s3_config cfg;
  int n_idle, cap_idle;
  CURL **idle; /* handles with their connections, kept for the next transaction */
} s3_store;

typedef struct s3_txn s3_txn;

typedef struct s3_file {
  kx_store_file base;
  kx_sink sink;
  s3_txn *t;
  char key[KX_S3_KEY_MAX];
  char upload_id[KX_S3_UPLOAD_ID_MAX];
  uint8_t *buf;
  size_t len, cap;
  int n_parts, cap_parts;
  char (*etags)[KX_S3_ETAG_MAX];
  int finished;  /* every part sent */
  int completed; /* the object is published */
} s3_file;

struct s3_txn {
  kx_store_txn base;
  int overwrite;
  long long deadline_ms; /* every request's (kx_s3_request); moved on when undoing */
  CURL *h;
  kx_s3_config cfg; /* the store's, credentials as at begin */
  int n, cap;
  s3_file **files;
};

static int key_of(const kx_s3_config *cfg, const char *rel, char *key, kx_error *err) {
  int n = snprintf(key, KX_S3_KEY_MAX, "%s%s", cfg->prefix, rel);
  if (n < 0 || n >= KX_S3_KEY_MAX)
    return kx_fail(err, KX_E_BAD_PATH, "output: the key for '%s' is longer than %d bytes",
                   kx_quote(rel).s, KX_S3_KEY_MAX - 1);
  return 0;
}

/* One request on the transaction's handle, by its deadline: 0 once answered. */
static int http(s3_txn *t, const kx_s3_request *r0, kx_s3_response *resp, kx_error *err) {
  kx_s3_request r = *r0;
  r.deadline_ms = t->deadline_ms;
  return kx_s3_http(t->h, &t->cfg, &t->cfg.cred, &r, resp, err);
}

/* One request on the transaction's handle; 0 for a 2xx answer, else -1 with *err set. */
static int call(s3_txn *t, const kx_s3_request *r, kx_s3_response *resp, kx_error *err) {
  if (http(t, r, resp, err) < 0)
    return -1;
  return kx_s3_status(&t->cfg, r, resp, err);
}

/* From here on the transaction is being undone: its requests get the undo budget. */
static void start_undo(s3_txn *t) {
  if (t->deadline_ms == 0)
    return; /* no timeout */
  long long undo = kx_s3_now_ms() + kx_s3_undo_ms(&t->cfg);
  if (t->deadline_ms < undo)
    t->deadline_ms = undo;
}

static void s3_txn_free(kx_store_txn *tx);

static int begin_txn(kx_store *st, int overwrite, kx_store_txn **out, kx_error *err) {
  s3_store *s = (s3_store *)st;
  s3_txn *t = calloc(1, sizeof *t);
  if (t == NULL)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  t->base.store = st;
  t->overwrite = overwrite;
  pthread_mutex_lock(&s->lock);
  t->cfg = s->cfg;
  t->deadline_ms = t->cfg.timeout_ms > 0 ? kx_s3_now_ms() + t->cfg.timeout_ms : 0;
  if (s->n_idle > 0)
    t->h = s->idle[--s->n_idle];
  pthread_mutex_unlock(&s->lock);
  if (t->h == NULL && (t->h = kx_s3_handle_new()) == NULL) {
    free(t);
    return kx_fail(err, KX_E_INTERNAL, "S3: curl_easy_init failed");
  }
  *out = &t->base;
  return 0;
}

/* 0 when key is not there (404), exists when it is. */
static int head_absent(s3_txn *t, const char *key, kx_error *err) {
  kx_s3_request r = {.method = "HEAD", .key = key};
  kx_s3_response resp;
  if (http(t, &r, &resp, err) < 0)
    return -1;
  int rc = 0;
  if (resp.status == 200)
    rc = kx_fail(err, KX_E_EXISTS, "output: 's3://%s/%s' already exists", t->cfg.bucket,
                 kx_quote(key).s);
  else if (resp.status != 404)
    rc = kx_s3_status(&t->cfg, &r, &resp, err);
  kx_s3_response_free(&resp);
  return rc;
}

static int s3_check(kx_store_txn *tx, const char *rel, kx_error *err) {
  s3_txn *t = (s3_txn *)tx;
  char key[KX_S3_KEY_MAX];
  if (key_of(&t->cfg, rel, key, err) < 0)
    return -1;
  return t->overwrite ? 0 : head_absent(t, key, err);
}

static int send_part(s3_file *f, const uint8_t *data, size_t len, kx_error *err) {
  s3_txn *t = f->t;
  if (f->n_parts == f->cap_parts) {
    int cap = f->cap_parts ? f->cap_parts * 2 : 4;
    void *p = realloc(f->etags, (size_t)cap * sizeof *f->etags);
    if (p == NULL)
      return kx_fail(err, KX_E_INTERNAL, "out of memory");
    f->etags = p;
    f->cap_parts = cap;
  }
  char num[16], query[3 * KX_S3_UPLOAD_ID_MAX + 64];
  snprintf(num, sizeof num, "%d", f->n_parts + 1);
  kx_s3_param q[] = {{"partNumber", num}, {"uploadId", f->upload_id}};
  if (kx_s3_query(q, 2, query, sizeof query) < 0)
    return kx_fail(err, KX_E_IO_ERROR, "S3: the upload id for '%s' is too long", f->key);
  kx_s3_request r = {.method = "PUT", .key = f->key, .query = query, .body = data, .body_len = len};
  kx_s3_response resp;
  int rc = call(t, &r, &resp, err);
  if (rc == 0 && !resp.etag[0])
    rc = kx_fail(err, KX_E_IO_ERROR, "S3: PUT s3://%s/%s part %s: no ETag in the answer",
                 t->cfg.bucket, f->key, num);
  if (rc == 0)
    strcpy(f->etags[f->n_parts++], resp.etag);
  kx_s3_response_free(&resp);
  return rc;
}

static int file_write(kx_sink *sink, const void *buf, size_t len, kx_error *err) {
  s3_file *f = (s3_file *)((char *)sink - offsetof(s3_file, sink));
  while (len > 0) {
    if (f->len == f->cap) {
      size_t cap = f->cap ? f->cap * 2 : 256u << 10;
      if (cap > PART_BYTES)
        cap = PART_BYTES;
      void *p = realloc(f->buf, cap);
      if (p == NULL)
        return kx_fail(err, KX_E_INTERNAL, "out of memory for '%s'", f->key);
      f->buf = p;
      f->cap = cap;
    }
    size_t k = f->cap - f->len < len ? f->cap - f->len : len;
    memcpy(f->buf + f->len, buf, k);
    f->len += k;
    buf = (const uint8_t *)buf + k;
    len -= k;
    sink->bytes += k;
    if (f->len == PART_BYTES) {
      if (send_part(f, f->buf, f->len, err) < 0)
        return -1;
      f->len = 0;
    }
  }
  return 0;
}

static int s3_open(kx_store_txn *tx, const char *rel, kx_store_file **out, kx_error *err) {
  s3_txn *t = (s3_txn *)tx;
  if (t->n == t->cap) {
    int cap = t->cap ? t->cap * 2 : 8;
    void *p = realloc(t->files, (size_t)cap * sizeof *t->files);
    if (p == NULL)
      return kx_fail(err, KX_E_INTERNAL, "out of memory");
    t->files = p;
    t->cap = cap;
  }
  s3_file *f = calloc(1, sizeof *f);
  if (f == NULL)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  f->t = t;
  f->sink.write = file_write;
  f->base.sink = &f->sink;
  if (key_of(&t->cfg, rel, f->key, err) < 0) {
    free(f);
    return -1;
  }
  kx_s3_request r = {.method = "POST", .key = f->key, .query = "uploads="};
  kx_s3_response resp;
  int rc = call(t, &r, &resp, err);
  if (rc == 0 &&
      kx_s3_xml_text(resp.body, resp.len, "UploadId", f->upload_id, sizeof f->upload_id) != 1)
    rc = kx_fail(err, KX_E_IO_ERROR, "S3: POST s3://%s/%s?uploads: no UploadId in the answer",
                 t->cfg.bucket, f->key);
  kx_s3_response_free(&resp);
  if (rc < 0) {
    free(f);
    return -1;
  }
  t->files[t->n++] = f; /* from here on abort cancels its upload */
  *out = &f->base;
  return 0;
}

static int s3_finish(kx_store_txn *tx, kx_store_file *file, int ok, kx_error *err) {
  (void)tx;
  s3_file *f = (s3_file *)file;
  if (ok && (f->len > 0 || f->n_parts == 0) && send_part(f, f->buf, f->len, err) < 0)
    ok = 0;
  free(f->buf);
  f->buf = NULL;
  f->len = f->cap = 0;
  f->finished = ok; /* the transaction keeps the file until commit or abort */
  return ok ? 0 : -1;
}

static void abort_upload(s3_txn *t, s3_file *f) {
  if (!f->upload_id[0] || f->completed)
    return;
  char query[3 * KX_S3_UPLOAD_ID_MAX + 32];
  kx_s3_param q[] = {{"uploadId", f->upload_id}};
  kx_s3_request r = {.method = "DELETE", .key = f->key, .query = query};
  kx_s3_response resp;
  kx_error ignored; /* an upload left behind is swept at the next start */
  if (kx_s3_query(q, 1, query, sizeof query) >= 0 && http(t, &r, &resp, &ignored) == 0)
    kx_s3_response_free(&resp);
  f->upload_id[0] = 0;
}

static int complete(s3_txn *t, s3_file *f, kx_error *err) {
  char query[3 * KX_S3_UPLOAD_ID_MAX + 32];
  kx_s3_param q[] = {{"uploadId", f->upload_id}};
  if (kx_s3_query(q, 1, query, sizeof query) < 0)
    return kx_fail(err, KX_E_IO_ERROR, "S3: the upload id for '%s' is too long", f->key);
  size_t len = 0;
  char *body = kx_s3_xml_complete((const char(*)[KX_S3_ETAG_MAX])f->etags, f->n_parts, &len);
  if (body == NULL)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  kx_s3_request r = {.method = "POST",
                     .key = f->key,
                     .query = query,
                     .body = body,
                     .body_len = len,
                     .header = t->overwrite ? NULL : "If-None-Match: *"};
  kx_s3_response resp;
  int rc = call(t, &r, &resp, err);
  char code[64];
  /* S3 may answer 200 and report the failure in the body */
  if (rc == 0 && kx_s3_xml_text(resp.body, resp.len, "Error", code, sizeof code) == 1 &&
      kx_s3_xml_text(resp.body, resp.len, "Code", code, sizeof code) == 1)
    rc = kx_fail(err, KX_E_IO_ERROR, "S3: completing s3://%s/%s: %s", t->cfg.bucket, f->key,
                 kx_quote(code).s);
  if (rc < 0 && err->code == KX_E_EXISTS)
    rc = kx_fail(err, KX_E_EXISTS, "output: 's3://%s/%s' already exists", t->cfg.bucket,
                 kx_quote(f->key).s);
  kx_s3_response_free(&resp);
  free(body);
  if (rc == 0)
    f->completed = 1;
  return rc;
}

static void s3_abort(kx_store_txn *tx) {
  s3_txn *t = (s3_txn *)tx;
  start_undo(t);
  for (int i = 0; i < t->n; i++) abort_upload(t, t->files[i]);
}

/* Waits until no other commit of this store shares a key with t's, then holds its keys'
 * stripes: within a daemon, the completions of two requests to one stem never interleave,
 * so the later request's set wins whole. Gives up at the transaction's deadline. */
static int hold_keys(s3_txn *t, uint64_t *mask, kx_error *err) {
  *mask = 0;
  for (int i = 0; i < t->n; i++) *mask |= kx_key_stripe(t->files[i]->key);
  long long wait = t->deadline_ms > 0 ? t->deadline_ms - kx_s3_now_ms() : -1;
  if (kx_key_stripes_hold(&((s3_store *)t->base.store)->committing, *mask,
                          wait < 0 && t->deadline_ms > 0 ? 0 : wait) == 0)
    return 0;
  *mask = 0;
  return kx_fail(err, KX_E_IO_ERROR,
                 "S3: another export to the same keys under s3://%s/%s was still being "
                 "committed at the S3 timeout",
                 t->cfg.bucket, kx_quote(t->cfg.prefix).s);
}

/* After a failed completion: deletes the objects this commit completed (without overwrite
 * they are new), and says in *err which ones stay (with overwrite: all of them, S3 keeps
 * no old version to put back). */
static void roll_back(s3_txn *t, kx_error *err) {
  start_undo(t);
  char left[KX_S3_KEY_MAX + 96] = "";
  int n_left = 0;
  for (int i = 0; i < t->n; i++) {
    s3_file *f = t->files[i];
    if (!f->completed)
      continue;
    if (!t->overwrite) {
      kx_s3_request r = {.method = "DELETE", .key = f->key};
      kx_s3_response resp;
      kx_error derr;
      int rc = call(t, &r, &resp, &derr);
      long status = resp.status;
      kx_s3_response_free(&resp);
      if (rc == 0 || status == 404)
        continue;
    }
    if (n_left++ == 0)
      snprintf(left, sizeof left, "s3://%s/%s", t->cfg.bucket, kx_quote(f->key).s);
  }
  if (n_left == 0)
    return;
  char more[32] = "";
  if (n_left > 1)
    snprintf(more, sizeof more, " and %d more", n_left - 1);
  char note[sizeof left + 160];
  int w = snprintf(note, sizeof note, "; not undone: %s%s %s", left, more,
                   t->overwrite ? "already replaced (overwrite)" : "left in place (DELETE failed)");
  char msg[sizeof err->message];
  snprintf(msg, sizeof msg, "%s", err->message);
  int room = (int)sizeof msg - 1 - (w > 0 ? w : 0);
  kx_fail(err, err->code, "%.*s%s", room > 0 ? room : 0, msg, note);
}

/* Completes every upload; on a failure removes the objects it had completed (without
 * overwrite they are new) and aborts the rest. */
static int s3_commit(kx_store_txn *tx, kx_error *err) {
  s3_txn *t = (s3_txn *)tx;
  int rc = 0;
  for (int i = 0; i < t->n && rc == 0; i++)
    if (!t->files[i]->finished)
      rc = kx_fail(err, KX_E_INTERNAL, "output: '%s' was not finished", t->files[i]->key);
  uint64_t mask = 0;
  if (rc < 0 || hold_keys(t, &mask, err) < 0) {
    s3_abort(tx);
    return -1;
  }
  /* Ceph RGW 16 ignores If-None-Match on CompleteMultipartUpload: look again, so that only
   * a key another daemon creates between this look and the completion escapes */
  for (int i = 0; i < t->n && rc == 0 && !t->overwrite; i++)
    rc = head_absent(t, t->files[i]->key, err);
  for (int i = 0; i < t->n && rc == 0; i++) rc = complete(t, t->files[i], err);
  if (rc < 0)
    roll_back(t, err);
  kx_key_stripes_release(&((s3_store *)tx->store)->committing, mask);
  if (rc == 0)
    return 0;
  s3_abort(tx);
  return -1;
}

static void s3_txn_free(kx_store_txn *tx) {
  s3_txn *t = (s3_txn *)tx;
  s3_store *s = (s3_store *)tx->store;
  for (int i = 0; i < t->n; i++) {
    free(t->files[i]->buf);
    free(t->files[i]->etags);
    free(t->files[i]);
  }
  free(t->files);
  pthread_mutex_lock(&s->lock);
  if (s->n_idle == s->cap_idle) {
    int cap = s->cap_idle ? s->cap_idle * 2 : 8;
    void *p = realloc(s->idle, (size_t)cap * sizeof *s->idle);
    if (p != NULL) {
      s->idle = p;
      s->cap_idle = cap;
    }
  }
  if (s->n_idle < s->cap_idle) {
    s->idle[s->n_idle++] = t->h;
    t->h = NULL;
  }
  pthread_mutex_unlock(&s->lock);
  if (t->h != NULL)
    curl_easy_cleanup(t->h);
  free(t);
}

/* Aborts every incomplete upload under the prefix, page by page. */
static int s3_recover(kx_store *st, kx_error *err) {
  kx_store_txn *tx = NULL;
  if (begin_txn(st, 1, &tx, err) < 0)
    return -1;
  s3_txn *t = (s3_txn *)tx;
  int removed = 0, rc = 0, more = 1;
  char *key_marker = strdup(""), *id_marker = strdup("");
  while (rc == 0 && more && key_marker && id_marker) {
    if (t->cfg.timeout_ms > 0) /* each page has the whole budget */
      t->deadline_ms = kx_s3_now_ms() + t->cfg.timeout_ms;
    char q[4 * KX_S3_KEY_MAX + 3 * KX_S3_UPLOAD_ID_MAX];
    kx_s3_param p[4] = {{"uploads", ""}, {"prefix", t->cfg.prefix}};
    int np = 2;
    if (*key_marker) {
      p[np++] = (kx_s3_param){"key-marker", key_marker};
      p[np++] = (kx_s3_param){"upload-id-marker", id_marker};
    }
    if (kx_s3_query(p, np, q, sizeof q) < 0) {
      rc = kx_fail(err, KX_E_IO_ERROR, "S3: listing uploads: a marker is too long");
      break;
    }
    kx_s3_request r = {.method = "GET", .query = q};
    kx_s3_response resp;
    kx_s3_upload_page page;
    if ((rc = call(t, &r, &resp, err)) == 0 &&
        kx_s3_xml_upload_page(resp.body, resp.len, &page) < 0)
      rc = kx_fail(err, KX_E_IO_ERROR, "S3: GET s3://%s/?uploads: not a ListMultipartUploadsResult",
                   t->cfg.bucket);
    kx_s3_response_free(&resp);
    if (rc < 0)
      break;
    for (int i = 0; i < page.n; i++) {
      s3_file f = {.completed = 0};
      snprintf(f.key, sizeof f.key, "%s", page.uploads[i].key);
      snprintf(f.upload_id, sizeof f.upload_id, "%s", page.uploads[i].upload_id);
      if (strncmp(f.key, t->cfg.prefix, strlen(t->cfg.prefix)) != 0)
        continue;
      abort_upload(t, &f);
      removed++;
    }
    more = page.truncated && page.next_key[0];
    free(key_marker);
    free(id_marker);
    key_marker = strdup(page.next_key);
    id_marker = strdup(page.next_upload_id);
    kx_s3_upload_page_free(&page);
  }
  if (rc == 0 && (!key_marker || !id_marker))
    rc = kx_fail(err, KX_E_INTERNAL, "out of memory");
  free(key_marker);
  free(id_marker);
  s3_txn_free(tx);
  return rc < 0 ? -1 : removed;
}

static int s3_uri(const kx_store *st, const char *rel, char *out, size_t cap) {
  const s3_store *s = (const s3_store *)st;
  int n = snprintf(out, cap, "s3://%s/%s%s", s->cfg.bucket, s->cfg.prefix, rel);
  return n < 0 || (size_t)n >= cap ? -1 : n;
}

/* Takes the lease (under hold_mu): 0, -1 refused, -2 the server could not be asked. */
static int take_lease(s3_store *s, kx_error *err) {
  pthread_mutex_lock(&s->lock);
  kx_s3_config cfg = s->cfg;
  pthread_mutex_unlock(&s->lock);
  int rc = kx_s3_lock_take(&cfg, &s->lease, err);
  memset(&cfg.cred, 0, sizeof cfg.cred);
  return rc;
}

/* 0 held; 1 not yet (the server could not be asked: the first transaction tries again,
 * then recovers); -1 refused. */
static int s3_hold(kx_store *st, kx_error *err) {
  s3_store *s = (s3_store *)st;
  pthread_mutex_lock(&s->hold_mu);
  s->hold_wanted = 1;
  int rc = s->lease != NULL ? 0 : take_lease(s, err);
  pthread_mutex_unlock(&s->hold_mu);
  return rc == -2 ? 1 : rc;
}

/* A held store's transactions run under its lease. One taken late (the server could not
 * be asked at hold, so its caller did not recover) is followed by the recovery here. */
static int ensure_lease(s3_store *s, kx_error *err) {
  pthread_mutex_lock(&s->hold_mu);
  int rc = 0;
  if (s->hold_wanted && s->lease == NULL && (rc = take_lease(s, err)) == 0) {
    kx_error rerr;
    s3_recover(&s->base, &rerr); /* what it cannot sweep now waits for the next start */
  }
  if (rc == 0 && s->lease != NULL && kx_s3_lock_lost(s->lease))
    rc = kx_fail(err, KX_E_IO_ERROR,
                 "S3: another kimodo-exportd took over the lease of output root 's3://%s/%s' "
                 "(it was not renewed in time); restart this daemon",
                 s->cfg.bucket, kx_quote(s->cfg.prefix).s);
  pthread_mutex_unlock(&s->hold_mu);
  return rc < 0 ? -1 : 0;
}

static int s3_begin(kx_store *st, int overwrite, kx_store_txn **out, kx_error *err) {
  if (ensure_lease((s3_store *)st, err) < 0)
    return -1;
  return begin_txn(st, overwrite, out, err);
}

static void s3_close(kx_store *st) {
  s3_store *s = (s3_store *)st;
  kx_s3_lock_release(s->lease);
  for (int i = 0; i < s->n_idle; i++) curl_easy_cleanup(s->idle[i]);
  free(s->idle);
  pthread_mutex_destroy(&s->lock);
  kx_key_stripes_destroy(&s->committing);
  pthread_mutex_destroy(&s->hold_mu);
  memset(&s->cfg.cred, 0, sizeof s->cfg.cred);
  free(s);
}

static const kx_store_ops s3_ops = {
    .begin = s3_begin,
    .check = s3_check,
    .open = s3_open,
    .finish = s3_finish,
    .commit = s3_commit,
    .abort = s3_abort,
    .txn_free = s3_txn_free,
    .recover = s3_recover,
    .hold = s3_hold,
    .uri = s3_uri,
    .close = s3_close,
    .file_buffer_bytes = PART_BYTES, /* one file at a time: one part buffer */
};

int kx_store_s3_open(const kx_s3_config *cfg, kx_store **out, kx_error *err) {
  *out = NULL;
  if (!cfg->cred.access_key[0] || !cfg->cred.secret_key[0])
    return kx_fail(err, KX_E_UNAUTHORIZED, "S3: no credentials for s3://%s", cfg->bucket);
  s3_store *s = calloc(1, sizeof *s);
  if (s == NULL)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  xmlInitParser(); /* once, before threads parse */
  kx_s3_http_init();
  s->base.ops = &s3_ops;
  s->cfg = *cfg;
  pthread_mutex_init(&s->lock, NULL);
  kx_key_stripes_init(&s->committing);
  pthread_mutex_init(&s->hold_mu, NULL);
  *out = &s->base;
  return 0;
}

void kx_store_s3_set_credentials(kx_store *st, const kx_s3_credentials *cred) {
  s3_store *s = (s3_store *)st;
  pthread_mutex_lock(&s->lock);
  s->cfg.cred = *cred;
  pthread_mutex_unlock(&s->lock);
  pthread_mutex_lock(&s->hold_mu);
  if (s->lease != NULL)
    kx_s3_lock_set_credentials(s->lease, cred);
  pthread_mutex_unlock(&s->hold_mu);
}
