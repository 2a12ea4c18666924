/* The readers, one file each (kimodo_npz.c, amass_read.c, bvh_read.c, csv_read.c), on what
 * is already in memory; import.c picks one for a file. */
#ifndef KX_IMPORT_READERS_H
#define KX_IMPORT_READERS_H

#include <stddef.h>

#include "import/imported.h"
#include "import/npz_read.h"

int kx_import_kimodo_npz(const kx_npz *z, const kx_import_options *o, kx_imported *out,
                         kx_error *err);
int kx_import_amass(const kx_npz *z, const kx_import_options *o, kx_imported *out, kx_error *err);
int kx_import_bvh(const char *text, size_t len, const kx_import_options *o, kx_imported *out,
                  kx_error *err);
int kx_import_csv(const char *text, size_t len, const kx_import_options *o, kx_imported *out,
                  kx_error *err);
/* csv_bones.c: a CSV whose first line starts with "Frame" (BONES-SEED's G1 layout), which
 * kx_import_csv hands over; 120 fps unless o->source_fps says otherwise. */
int kx_import_csv_bones(const char *text, size_t len, const kx_import_options *o, kx_imported *out,
                        kx_error *err);

#endif
