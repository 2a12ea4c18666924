/* Output naming (Kimodo's stem rule), confinement in the output root, and
 * all-or-nothing staging: temporaries in the target folder renamed into place at commit. */
#ifndef KX_PATHS_H
#define KX_PATHS_H

#include <stddef.h>

#include "formats.h"
#include "kxp.h"

#define KX_PATH_MAX 4096
#define KX_TMP_PREFIX ".kxtmp-" /* temporaries; removed at start-up */

/* Checks a stem (relative, no "."/".." or empty components, no control characters,
 * not absolute, strips one trailing ".npz"/".bvh"/".csv") and returns the cleaned stem and
 * its basename. bad_path errors name the field "output". */
int kx_paths_clean_stem(const char *stem, char *clean, size_t clean_cap, char *base,
                        size_t base_cap, kx_error *err);

/* Relative output path of one file: `n_samples` decides single vs folder naming. */
int kx_paths_output(const char *clean_stem, const char *base, int n_samples, int sample,
                    const kx_format_desc *fmt, char *out, size_t cap, kx_error *err);

typedef struct kx_staged_file {
  char rel[KX_PATH_MAX];  /* final path relative to root */
  char tmp[KX_PATH_MAX];  /* temporary path relative to root (once an overwrite without
                           * RENAME_EXCHANGE placed the file: the old target's backup) */
  int committed;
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
} kx_stage;

void kx_stage_init(kx_stage *st, int root_fd, int overwrite, int do_fsync);
/* Fails with `exists` when rel exists and overwrite is off, `bad_path` when a folder on the
 * way is not a folder or resolves outside the root. Called for every file of a request
 * before anything is written, so a refused request creates nothing. */
int kx_stage_check(kx_stage *st, const char *rel, kx_error *err);
/* Creates missing parent folders (confined to the root) and an exclusive temporary file
 * beside rel; returns its fd (caller writes and closes it) or -1. */
int kx_stage_open(kx_stage *st, const char *rel, kx_error *err);
/* Renames every temporary into place (no-replace unless overwrite); on failure undoes
 * what it placed and removes the rest itself (as kx_stage_abort), so the caller only frees. */
int kx_stage_commit(kx_stage *st, kx_error *err);
/* Removes temporaries and the folders the stage created. */
void kx_stage_abort(kx_stage *st);
/* Frees the stage's memory and closes its folder; call it once for every kx_stage_init. */
void kx_stage_free(kx_stage *st);

/* Opens (creating if needed) the output root; returns a directory fd or -1. */
int kx_paths_open_root(const char *root, kx_error *err);
/* Removes leftover temporaries (KX_TMP_PREFIX) below the root; returns how many. */
int kx_paths_remove_temporaries(int root_fd);

/* Fails with bad_path when two of the n paths of one request are equal (e.g. stem "amass",
 * several SMPL-X samples, formats npz and amass). */
int kx_paths_check_unique(const char *const *paths, int n, kx_error *err);

/* Opens folder `dir` ("" is the root itself) below the root, following only symbolic links
 * that stay inside it (openat2 RESOLVE_BENEATH; absolute links are refused). Without
 * openat2, or with walk set (for tests), walks one component at a time and refuses every
 * symbolic link. Returns a directory fd or -1 with bad_path / io_error in *err. */
int kx_paths_open_dir(int root_fd, const char *dir, int walk, kx_error *err);

/* rel as error messages show it: whole when shorter than cap, else its head and its tail
 * (the file name) around "...", cut at UTF-8 character boundaries. */
#define KX_SHOWN_MAX 200
void kx_paths_shown(const char *rel, char *out, size_t cap);

/* For tests only: makes staging act as on a file system without RENAME_EXCHANGE
 * (KX_PATHS_NO_EXCHANGE), or without it and without hard links (KX_PATHS_NO_LINK);
 * KX_PATHS_REAL restores the real calls. Process-wide; set it while no stage commits. */
enum { KX_PATHS_REAL = 0, KX_PATHS_NO_EXCHANGE = 1, KX_PATHS_NO_LINK = 2 };
void kx_paths_test_fallback(int mode);

#endif
