/* Folders below a local output root, resolved so that nothing leaves it. */
#ifndef KX_CONFINE_H
#define KX_CONFINE_H

#include "common/kx_error.h"

/* Opens folder `dir` ("" is the root itself) below the root, following only symbolic links
 * that stay inside it (openat2 RESOLVE_BENEATH; absolute links are refused). Without
 * openat2, or with walk set (for tests), walks one component at a time and refuses every
 * symbolic link. Returns a directory fd or -1 with bad_path / io_error in *err. */
int kx_confine_open_dir(int root_fd, const char *dir, int walk, kx_error *err);
/* Opens (creating if needed) the output root; returns a directory fd or -1. */
int kx_confine_open_root(const char *root, kx_error *err);

/* For the stage: the same resolution returning a directory fd or -errno, whether openat2
 * is in use, and the bad_path / io_error message for an errno met on folder `dir`. */
int kx_confine_resolve(int root_fd, const char *dir, int walk);
int kx_confine_have_openat2(void);
int kx_confine_fail(kx_error *err, const char *dir, int e);
/* Folder `name` (one component) in dfd, never through a symbolic link: a fd or -errno
 * (-ELOOP for a link). */
int kx_confine_open_component(int dfd, const char *name);

#endif
