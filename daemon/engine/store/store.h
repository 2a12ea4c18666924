/* Where a request's files go: the storage interface the job writes through.
 *
 * The promise every store keeps: a transaction's files become visible all together at
 * kx_store_commit, or not at all. Before commit nothing a reader can list or open under the
 * target names has changed; a failed or aborted transaction leaves the store as it found it
 * (files it would have replaced keep their old bytes); a crash before commit leaves only
 * temporaries that kx_store_recover removes at the next start. Without `overwrite` an
 * existing target refuses the transaction (exists), checked before anything is written.
 *
 * Use: begin, check every target, open/write/finish each file, then commit (or abort), and
 * always kx_store_txn_free. A store is shared by threads; a transaction belongs to one. */
#ifndef KX_STORE_H
#define KX_STORE_H

#include <stddef.h>
#include <stdint.h>

#include "common/kx_error.h"
#include "store/s3_config.h"
#include "export/sink.h"

typedef struct kx_store kx_store;
typedef struct kx_store_txn kx_store_txn;
typedef struct kx_store_file kx_store_file;

typedef struct kx_store_ops {
  int (*begin)(kx_store *s, int overwrite, kx_store_txn **out, kx_error *err);
  int (*check)(kx_store_txn *t, const char *rel, kx_error *err);
  int (*open)(kx_store_txn *t, const char *rel, kx_store_file **out, kx_error *err);
  int (*finish)(kx_store_txn *t, kx_store_file *f, int ok, kx_error *err);
  /* optional: writes out what f's sink holds, without the transaction (so from the file's
   * own thread while others open or finish theirs); finish does it otherwise */
  int (*flush)(kx_store_file *f, kx_error *err);
  int (*commit)(kx_store_txn *t, kx_error *err);
  void (*abort)(kx_store_txn *t);
  void (*txn_free)(kx_store_txn *t);
  int (*recover)(kx_store *s, kx_error *err);
  /* optional: takes the root for this process before recover (S3: its lease) */
  int (*hold)(kx_store *s, kx_error *err);
  /* optional: the name a reply shows for rel (NULL: rel itself) */
  int (*uri)(const kx_store *s, const char *rel, char *out, size_t cap);
  void (*close)(kx_store *s);
  /* optional: kx_store_defer_release and kx_store_release_replaced */
  void (*defer_release)(kx_store *s, int on);
  void (*release_replaced)(kx_store *s);
  /* optional: kx_store_reuse_replaced */
  void (*reuse_replaced)(kx_store *s, int on);
  /* 1: the files of one transaction may be written (through their sinks) from several
   * threads at once; open, finish and the rest stay one call at a time */
  int files_in_parallel;
  /* memory an open file holds besides KX_STORE_FILE_BYTES (S3: the part being filled) */
  uint64_t file_buffer_bytes;
} kx_store_ops;

struct kx_store {
  const kx_store_ops *ops;
};
struct kx_store_txn {
  kx_store *store;
};
struct kx_store_file {
  kx_sink *sink; /* where the file's bytes go */
};

/* An upper bound of what an open transaction holds per file, in every store but the
 * in-memory one (which holds the files' bytes): the local store's staged entry (two
 * KX_PATH_MAX paths) twice over, for its array's growth by doubling. A store that buffers
 * a file's bytes says how many in kx_store_file_buffer_bytes. */
#define KX_STORE_FILE_BYTES (UINT64_C(4) * 4096 + 64)
/* and per folder it creates (one KX_PATH_MAX path, twice over) */
#define KX_STORE_DIR_BYTES (UINT64_C(2) * 4096)

/* Whether a transaction's files may be written from several threads at once (ops). */
int kx_store_files_in_parallel(const kx_store *s);
/* What one open file holds in memory besides KX_STORE_FILE_BYTES (0 but for S3). */
uint64_t kx_store_file_buffer_bytes(const kx_store *s);
/* Starts a transaction; overwrite: existing targets are replaced at commit. */
int kx_store_begin(kx_store *s, int overwrite, kx_store_txn **out, kx_error *err);
/* Refuses rel before anything is written: exists (without overwrite), bad_path (a folder
 * on the way is not one, or leaves the store), io_error. */
int kx_store_check(kx_store_txn *t, const char *rel, kx_error *err);
/* A new file for rel, invisible until commit; write it through kx_store_sink. */
int kx_store_open(kx_store_txn *t, const char *rel, kx_store_file **out, kx_error *err);
kx_sink *kx_store_sink(kx_store_file *f);
/* Before kx_store_finish, optional: the file's bytes written out. It touches the file only,
 * (t is only read for its store), so with files_in_parallel it needs no lock shared with
 * the transaction's other calls. */
int kx_store_flush(kx_store_txn *t, kx_store_file *f, kx_error *err);
/* Ends a file opened by kx_store_open (ok = 0: its writer failed; the file is dropped at
 * abort). Returns -1 when the file could not be completed (a deferred write error). Frees f. */
int kx_store_finish(kx_store_txn *t, kx_store_file *f, int ok, kx_error *err);
/* Publishes every finished file at once; on failure undoes what it did, as abort. */
int kx_store_commit(kx_store_txn *t, kx_error *err);
void kx_store_abort(kx_store_txn *t);
void kx_store_txn_free(kx_store_txn *t);
/* At start, before any transaction: removes what interrupted transactions left. Returns how
 * many leftovers it removed, or -1 with *err set when it could not safely look. */
int kx_store_recover(kx_store *s, kx_error *err);
/* Before recover, by the one process that owns the root: takes what keeps other writers
 * off the root, inside it and around it until close (the local store takes its lock at
 * open; S3 its lease, s3_lock.h). 0 held; -1 refused, naming the other root; 1 not yet,
 * *err saying why (S3: the server could not be asked): do not recover, the store takes
 * it, and recovers, before its first transaction, which fails while it cannot. */
int kx_store_hold(kx_store *s, kx_error *err);
void kx_store_close(kx_store *s);
/* on: a commit that replaces files still drops their old versions' names before it returns,
 * but the local store keeps the last descriptor of up to KX_STORE_HELD_MAX of them, so that
 * freeing their pages (what makes an unlink of a large file slow) happens in
 * kx_store_release_replaced, which the daemon calls after the reply. Off by default; a
 * no-op for the other stores. */
#define KX_STORE_HELD_MAX 16
void kx_store_defer_release(kx_store *s, int on);
/* Closes what kx_store_defer_release kept; any thread. Also done by kx_store_close. With
 * kx_store_reuse_replaced also removes the kept versions unused for a second. */
void kx_store_release_replaced(kx_store *s);
/* on: the local store keeps up to 16 replaced versions, at their temporary names beside
 * their targets, and writes later temporaries of those folders over them instead of
 * making new files (when nothing else has them open: store/recycle.h); an unused one is
 * removed by kx_store_release_replaced once it is a second old (the daemon also calls it
 * every second), all of them by kx_store_close (and
 * a crash's by the start-up sweep). Off by default; a no-op for the other stores. */
void kx_store_reuse_replaced(kx_store *s, int on);
/* What a reply calls rel: rel itself for the local and memory stores, s3://BUCKET/KEY for
 * S3. Returns the length, or -1 when it does not fit in cap. */
int kx_store_uri(const kx_store *s, const char *rel, char *out, size_t cap);

/* ---- the local store: files in a folder ---------------------------------------- */

/* Opens (creating it if needed) the output root and takes its lock: one process per root,
 * since recovery deletes temporaries a live writer may own. Another holder of the lock is
 * refused with io_error; a file system without locks is accepted, and recover then refuses
 * to sweep. fsync: files and folders are synced around the renames. */
int kx_store_local_open(const char *root, int fsync, kx_store **out, kx_error *err);
/* The root's directory fd (for tests). */
int kx_store_local_root_fd(const kx_store *s);

/* ---- the memory store: files in memory, for tests and in-process use ----------- */

int kx_store_memory_new(kx_store **out, kx_error *err);
/* A committed file's bytes, NULL when rel is not there. */
const uint8_t *kx_store_memory_get(const kx_store *s, const char *rel, size_t *len);
/* Committed files so far. */
int kx_store_memory_count(const kx_store *s);

/* ---- the S3 store: objects in an S3-compatible bucket (s3_config.h) ------------ */

/* What a reader of the bucket sees, and when (multipart uploads, completed together):
 * - While a transaction runs, each file is a multipart upload whose parts are sent but which
 *   is not completed: nothing under the target keys changes or appears.
 * - At commit the uploads are completed one after another. Each object appears whole, with
 *   all of its bytes, at its completion (never a partial or torn object), but between the
 *   first and the last completion a reader can list some of the request's objects and not
 *   yet the others.
 * - A failed completion fails the commit: objects this commit already completed are deleted
 *   again when `overwrite` is off (they were new), the other uploads are aborted. With
 *   overwrite, objects already completed keep their new bytes (S3 keeps no old version to
 *   put back).
 * - Without overwrite an existing key refuses the transaction at check (HEAD), before any
 *   upload starts; commit looks again (HEAD) before the first completion, and each
 *   completion carries If-None-Match: *, so a server that supports it (AWS) refuses a key
 *   another writer created meanwhile (exists). Ceph RGW 16 ignores that header on
 *   completions: there, two writers completing one new key within the milliseconds between
 *   the second look and the completion can both succeed, and the later object wins.
 * - Within one store, commits that share a key run one after another (their completions
 *   never interleave), so of two overwriting requests to one stem the later one's set
 *   is what stays, whole. Across processes nothing orders completions: one daemon per
 *   prefix, which kx_store_hold enforces (s3_lock.h).
 * - A crash leaves incomplete uploads (invisible, but stored): kx_store_recover aborts
 *   every incomplete upload under the prefix. Run it only after kx_store_hold: the lease
 *   keeps it off another live daemon's uploads, on this prefix or a nested one.
 * - Every request of a transaction ends (or fails with io_error naming S3) within the
 *   S3 timeout from its begin, retries included (kx_s3_config.timeout_ms); aborting what
 *   it started gets kx_s3_undo_ms more. A failed rollback names the objects it left.
 * The store does not contact the server until kx_store_hold, recover or the first
 * transaction. */
int kx_store_s3_open(const kx_s3_config *cfg, kx_store **out, kx_error *err);
/* Takes new credentials for the transactions that begin from now on (SIGHUP). */
void kx_store_s3_set_credentials(kx_store *s, const kx_s3_credentials *cred);

/* ---- a store from a root string ------------------------------------------------ */

typedef struct kx_store_root_opts {
  int fsync;                       /* the local store's */
  const char *s3_endpoint;         /* NULL or "": AWS for the region */
  const char *s3_region;           /* NULL or "": us-east-1 */
  const char *s3_credentials_file; /* NULL: the AWS environment variables, else
                                    * ~/.aws/credentials */
  int s3_virtual_hosted;           /* BUCKET.HOST addressing also with an endpoint */
  long s3_timeout_ms;              /* a transaction's S3 requests end within this; 0: the default
                       * (KX_S3_DEFAULT_TIMEOUT_MS), < 0: none */
} kx_store_root_opts;

/* A folder (the local store) or s3://BUCKET/PREFIX (the S3 store); o may be NULL. No
 * recovery: the caller runs kx_store_recover when it owns the root. */
int kx_store_open_root(const char *root, const kx_store_root_opts *o, kx_store **out,
                       kx_error *err);
int kx_store_root_is_s3(const char *root);
/* For an s3:// root: its settings parse and its credentials load (no network); else 0. */
int kx_store_check_root(const char *root, const kx_store_root_opts *o, kx_error *err);
/* An s3:// root's settings, with its credentials, as kx_store_open_root would use them (no
 * network): for a reader of the bucket (s3_read.h). */
int kx_store_root_s3_config(const char *root, const kx_store_root_opts *o, kx_s3_config *cfg,
                            kx_error *err);

#endif
