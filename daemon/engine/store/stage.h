/* All-or-nothing staging of a request's files in a local folder (the local store's
 * mechanics): temporaries beside their targets, renamed into place at commit. */
#ifndef KX_STAGE_H
#define KX_STAGE_H

#include "common/kx_error.h"
#include "store/path.h"
#include "store/recycle.h"

typedef struct kx_staged_file {
  char rel[KX_PATH_MAX]; /* final path relative to root */
  char tmp[KX_PATH_MAX]; /* temporary path relative to root (once an overwrite without
                           * RENAME_EXCHANGE placed the file: the old target's backup) */
  int committed;
  int reused; /* the temporary is a replaced version written over (recycle.h) */
} kx_staged_file;

typedef struct kx_stage {
  int root_fd;
  int overwrite;
  int fsync;
  int n_files, cap_files;
  kx_staged_file *files;
  int n_dirs, cap_dirs;
  char (*dirs)[KX_PATH_MAX]; /* folders this stage created, to remove on abort */
  /* The folder of the last file looked at, kept open while consecutive files share it
   * (-1: none); dir is its path relative to the root. Closed by kx_stage_free. */
  int dir_fd;
  char dir[KX_PATH_MAX];
  /* NULL: commit unlinks a replaced file's old version outright. Else commit opens it
   * before the unlink and hands keep_fd that last descriptor (0: taken; -1: the stage
   * closes it), so the cost of freeing its pages moves to whoever closes it later. */
  int (*keep_fd)(void *ctx, int fd);
  void *keep_ctx;
  /* NULL: every temporary is a new file. Else replaced versions are kept there and written
   * over as later temporaries of their folder (recycle.h). */
  kx_recycle *recycle;
} kx_stage;

void kx_stage_init(kx_stage *st, int root_fd, int overwrite, int do_fsync);
/* Fails with `exists` when rel exists and overwrite is off, `bad_path` when a folder on the
 * way is not a folder or resolves outside the root. Called for every file of a request
 * before anything is written, so a refused request creates nothing. */
int kx_stage_check(kx_stage *st, const char *rel, kx_error *err);
/* Creates missing parent folders (confined to the root) and an exclusive temporary file
 * beside rel; returns its fd (caller writes and closes it) or -1. A temporary that is a
 * reused version (kx_stage_last_reused) holds old bytes: the caller truncates it to what it
 * wrote. */
int kx_stage_open(kx_stage *st, const char *rel, kx_error *err);
static inline int kx_stage_last_reused(const kx_stage *st) {
  return st->n_files > 0 && st->files[st->n_files - 1].reused;
}
/* Renames every temporary into place (no-replace unless overwrite); on failure undoes
 * what it placed and removes the rest itself (as kx_stage_abort), so the caller only frees. */
int kx_stage_commit(kx_stage *st, kx_error *err);
/* Removes temporaries and the folders the stage created. */
void kx_stage_abort(kx_stage *st);
/* Frees the stage's memory and closes its folder; call it once for every kx_stage_init. */
void kx_stage_free(kx_stage *st);

/* For tests only: makes staging act as on a file system without RENAME_EXCHANGE
 * (KX_PATHS_NO_EXCHANGE), or without it and without hard links (KX_PATHS_NO_LINK);
 * KX_PATHS_REAL restores the real calls. Process-wide; set it while no stage commits. */
enum { KX_PATHS_REAL = 0, KX_PATHS_NO_EXCHANGE = 1, KX_PATHS_NO_LINK = 2 };
void kx_stage_test_fallback(int mode);

#endif
