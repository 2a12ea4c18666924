/* Inputs of `kimodo-export convert`: files and folders (walked recursively, sorted). */
#ifndef KX_CONVERT_WALK_H
#define KX_CONVERT_WALK_H

#include <stdint.h>

#include "common/kx_error.h"

struct kx_s3_reader;

typedef struct kx_input {
  char *path;      /* as opened (s3://BUCKET/KEY for an object) */
  char *rel;       /* the path under its root (its name for a file given alone), with extension:
                  what --shard hashes */
  char *stem;      /* output stem: rel without extension */
  char *error;     /* not NULL: the walk could not read it (an unreadable folder): it fails with
                  this, one failure among the others */
  int reader;      /* an S3 object: its bucket's reader in kx_inputs.readers; -1 a local file */
  const char *key; /* an S3 object: its key (inside path) */
  uint64_t size;   /* an S3 object: its size as listed */
} kx_input;

typedef struct kx_dir_id {
  unsigned long long dev, ino;
} kx_dir_id;

typedef struct kx_inputs {
  int n, cap;
  kx_input *v;
  int n_dirs, cap_dirs; /* folders walked, by device and inode: a link loop is walked once */
  kx_dir_id *dirs;
  int skipped;   /* entries skipped, each reported on stderr with why */
  int n_readers; /* one per s3:// argument (convert_s3.h), closed by kx_inputs_free */
  struct kx_s3_reader **readers;
} kx_inputs;

/* Files as given; folders walked, each under its own name when several arguments are
 * given (like `cp -r a b OUT/`). A folder reached again (a link loop) is skipped; so are
 * links to nothing, FIFOs, sockets and devices; each skip is reported on stderr with why
 * (prefix: the command's name). An unreadable folder becomes an input that fails. */
int kx_inputs_collect(kx_inputs *in, char **args, int n, const char *prog, kx_error *err);
/* The same one argument at a time: kx_inputs_init, then kx_inputs_add_arg for each (several:
 * more than one argument is given). An s3:// argument is refused here (convert_s3.h). */
void kx_inputs_init(kx_inputs *in);
int kx_inputs_add_arg(kx_inputs *in, const char *arg, int several, const char *prog, kx_error *err);
/* 1 when name ends with an extension a folder walk takes (.npz .bvh .csv, any case). */
int kx_inputs_is_motion_name(const char *name);
/* One input at path with its path rel under its root (the stem: rel without extension). */
int kx_inputs_add(kx_inputs *in, const char *path, const char *rel, kx_error *err);
/* Inputs that would write to one output stem (Kimodo's stem rule: "walk.bvh" and
 * "walk.npz", "run.bvh" and "run.bvh.bvh"; with output, every input's stem is it): *clash
 * (malloc'd, one per input) holds another such input's index, -1 for none. Found before
 * anything is written, so the run refuses them all rather than let one replace another. */
int kx_inputs_clashes(const kx_inputs *in, const char *output, int **clash, kx_error *err);
/* Input i's refusal for its clash with `other`, naming both and the stem. Returns -1. */
int kx_inputs_clash_error(const kx_inputs *in, int i, int other, kx_error *err);
void kx_inputs_free(kx_inputs *in);

#endif
