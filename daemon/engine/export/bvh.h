/* A BVH file in parts (kx_export_bvh's bytes, formats.h): Kimodo's text (bvh_euler
 * "wrapped") carries nothing from one frame to the next, so its motion lines can be made on
 * several threads and joined in order. The other bvh_euler modes unwrap each channel over
 * the frames before, so they are one part only. */
#ifndef KX_BVH_H
#define KX_BVH_H

#include <stddef.h>

#include "export/options.h"
#include "motion/motion.h"

/* An upper bound of a part's text per frame (somaskel77's motion line is at most ~6 KB;
 * a part's buffer is that for each of its frames and 64 KiB); the parts' other buffers are
 * within KX_EXPORT_WORK_FIXED together. */
#define KX_BVH_PART_BYTES_PER_FRAME 6144

/* Whether kx_bvh_part can split the file opts asks for. */
int kx_bvh_parts_ok(const kx_option_set *opts);

/* Part `part` (0 .. n_parts-1, n_parts <= T) of kx_export_bvh's file of m: part 0 the header
 * and the first lines; part i the lines of frames [T·i/n_parts, T·(i+1)/n_parts). The parts
 * in order are the file, byte for byte. *text (malloc'd, the caller frees it) holds *len
 * bytes. Returns 0, or -1 with *err set (and *text NULL). */
int kx_bvh_part(const kx_motion *m, const kx_option_set *opts, int part, int n_parts, char **text,
                size_t *len, kx_error *err);

#endif
