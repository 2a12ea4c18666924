/* convert's s3://BUCKET/PREFIX inputs: the objects under the prefix, listed (ListObjectsV2,
 * every page) and taken as a folder walk takes files, then each read into memory (GET)
 * within what is left of --max-input and imported as a local file of its name would be. */
#ifndef KX_CONVERT_S3_H
#define KX_CONVERT_S3_H

#include "convert_walk.h"
#include "import/import.h"
#include "store/store.h"

/* Adds the objects under uri (s3://BUCKET[/PREFIX]; the --s3-* flags in o) whose names end
 * in .npz, .bvh or .csv, but those with a segment starting with '.' (as a folder walk skips
 * hidden entries), each with its key under the prefix as its path (under the prefix's last
 * segment, or the bucket, when several arguments are given, as `cp -r` names folders). A
 * URI naming one object (s3://BUCKET/dir/walk.npz) adds that object under its name. Nothing
 * under the prefix at all is io_error naming the URI; page_keys: keys a listing page asks
 * for (0: the server's default). */
int kx_inputs_add_s3(kx_inputs *in, const char *uri, int several, const kx_store_root_opts *o,
                     int page_keys, kx_error *err);

/* Reads the S3 input f (f->reader >= 0) as kx_import_file reads a file: refused (too_large)
 * from its listed size, then while it arrives, when over what io's budget has left. */
int kx_input_import_s3(const kx_inputs *in, const kx_input *f, kx_import_format from,
                       const kx_import_options *io, kx_imported *out, kx_error *err);

#endif
