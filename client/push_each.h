/* kimodo-export push --each: one export request per input file (any format the importers
 * read; folders walked as convert walks them), pipelined on one connection, so files of
 * different lengths and skeletons go in one command. Each file's stem is the one convert
 * gives it, under --output when given. */
#ifndef KX_PUSH_EACH_H
#define KX_PUSH_EACH_H

#include "import/import.h"
#include "kxclient.h"
#include "export/options.h"
#include "reqopts.h"

typedef struct kx_push_each_opts {
  const char *output; /* NULL, or a folder the stems go under */
  const char *const *formats;
  int n_formats; /* < 0: the daemon's defaults */
  int compress, keep_going;
  kx_import_options import;  /* how files are read (source_fps, --bvh-rest, ...) */
  const kx_reqopts *reqopts; /* the request options given (overwrite, complete, ...) */
  const kx_option_set *options;
  uint64_t max_input; /* bytes all the files may hold together (--max-input) */
  /* connects once the inputs are known to exist */
  int (*connect)(void *ctx, kx_client **c, kx_error *err);
  void *connect_ctx;
} kx_push_each_opts;

/* Exit status: 0 every file exported, 1 a local or transport failure (cannot connect,
 * connection lost), 2 a file failed (unreadable, or the daemon refused it). */
int kx_push_each(char **paths, int n_paths, const kx_push_each_opts *o);

#endif
