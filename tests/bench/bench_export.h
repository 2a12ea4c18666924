/* In-process exporter timings (parts 1 and 2 of the benchmark table). */
#ifndef KX_BENCH_EXPORT_H
#define KX_BENCH_EXPORT_H

#include <stdio.h>

#include "bench_clips.h"

/* Times every format that applies to each clip (or only the format labelled `only`:
 * npz, npz_c, bvh, csv, amass), `reps` runs each, writing into out_dir; one JSON line per
 * row to `out`. Leaves keep_<clip>_<label>.<ext> in out_dir for the numpy side. */
int kxb_run_export(const kxb_clip *clips, int n_clips, const char *out_dir, int reps,
                   const char *only, FILE *out, kx_error *err);

#endif
