/* Part 1 and the C half of part 2: each exporter in process, writing a fresh file in the
 * output folder (open, export through the daemon's file sink, close), against a plain
 * write(2) of the same bytes to a fresh file in the same folder (the floor). Also the
 * exporter into memory (no file system) and the motion normalisation each request pays.
 * Reps of ours and of the floor alternate, so drift hits both alike, and swap order every
 * rep, so each follows the in-memory export (whose stores evict the page-cache pages the
 * last unlink freed, which the next file reuses) as often as the other. floor_ratio pairs
 * each of ours with the floor in the same place of the next rep (see paired_ratio). One JSON
 * line per row. */
#include "bench_export.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "bench_util.h"
#include "export/formats.h"
#include "export/sink.h"

typedef struct fmt_case {
  const char *label;  /* "npz", "npz_c", ... */
  const char *format; /* table name */
  int compress;
} fmt_case;

static const fmt_case kxb_cases[] = {
    {"npz", "npz", 0}, {"npz_c", "npz", 1}, {"bvh", "bvh", 0},     {"glb", "glb", 0},
    {"fbx", "fbx", 0}, {"csv", "csv", 0},   {"amass", "amass", 0}, {"tracker", "tracker", 0},
};

static int export_to_file(const kx_format_desc *fd, const kx_motion *m, const kx_option_set *opts,
                          const char *path, kx_error *err) {
  int fd_out = open(path, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd_out < 0)
    return kx_fail(err, KX_E_IO_ERROR, "%s: %s", path, strerror(errno));
  kx_file_sink fs;
  int rc = kx_file_sink_init(&fs, fd_out, path, err);
  if (rc == 0)
    rc = fd->export_fn(m, opts, &fs.base, err);
  if (rc == 0)
    rc = kx_file_sink_flush(&fs, err);
  kx_file_sink_release(&fs);
  if (close(fd_out) < 0 && rc == 0)
    rc = kx_fail(err, KX_E_IO_ERROR, "%s: close", path);
  return rc;
}

static int write_plain(const char *path, const uint8_t *p, size_t n, kx_error *err) {
  int fd = open(path, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0)
    return kx_fail(err, KX_E_IO_ERROR, "%s: %s", path, strerror(errno));
  while (n > 0) {
    ssize_t w = write(fd, p, n);
    if (w <= 0) {
      close(fd);
      return kx_fail(err, KX_E_IO_ERROR, "%s: write failed", path);
    }
    p += w;
    n -= (size_t)w;
  }
  return close(fd) == 0 ? 0 : kx_fail(err, KX_E_IO_ERROR, "%s: close", path);
}

/* The median of floor/ours over pairs that ran in the same place of adjacent reps: rep r
 * runs ours first when r is even, so floor[r + 1] / ours[r] pairs the first places and
 * floor[r] / ours[r + 1] the second ones. The second one runs after the first's unlink (its
 * freed pages still in cache) and the first after the in-memory export: the two places'
 * times differ (the floor's by ~10 %), so the median over all reps of each lands between
 * two clusters and moved 69-88 % between runs of one binary; pairs within one place and
 * adjacent in time moved 77-83 %, around the same centre. scratch holds 2 * (reps - 1). */
static double paired_ratio(const double *ours, const double *floor, int reps, double *scratch) {
  if (reps < 2)
    return ours[0] > 0 ? floor[0] / ours[0] : 0;
  size_t n = 0;
  for (int r = 0; r + 1 < reps; r++) {
    scratch[n++] = floor[r + 1] / ours[r];
    scratch[n++] = floor[r] / ours[r + 1];
  }
  return kxb_median(scratch, n);
}

/* One (clip, format) row. */
static int bench_case(const kxb_clip *c, kx_motion *m, const fmt_case *fc, const char *out_dir,
                      int reps, FILE *out, kx_error *err) {
  const kx_format_desc *fd = kx_format_find(fc->format);
  if (fd == NULL || !(fd->skeletons & KX_SKEL_BIT(m->input_skeleton)))
    return 0;
  kx_option_set opts;
  kx_options_init(&opts);
  kx_options_set_bool(&opts, "compress", fc->compress, NULL);

  /* the bytes, once, for the floor and the numpy side */
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  if (fd->export_fn(m, &opts, &ms.base, err) < 0) {
    kx_mem_sink_release(&ms);
    return -1;
  }
  int rc = -1;
  double *t_file = calloc((size_t)reps, sizeof(double));
  double *t_floor = calloc((size_t)reps, sizeof(double));
  double *t_mem = calloc((size_t)reps, sizeof(double));
  double *c_mem = calloc((size_t)reps, sizeof(double));
  double *c_file = calloc((size_t)reps, sizeof(double));
  double *c_floor = calloc((size_t)reps, sizeof(double));
  double *pairs = calloc(2 * (size_t)reps, sizeof(double));
  /* The floor writes from a page-aligned copy: the kernel's copy into the page cache took
   * ~10 % longer here when the source sits 64..2900 bytes before its destination's offset
   * within a page and not on the same offset within a cache line (4K aliasing, likely), so a
   * heap buffer's accidental address would move the floor by that much. */
  uint8_t *floor_src = aligned_alloc(4096, (ms.len / 4096 + 1) * 4096);
  if (!t_file || !t_floor || !t_mem || !c_mem || !c_file || !c_floor || !pairs || !floor_src) {
    kx_fail(err, KX_E_INTERNAL, "bench: out of memory");
    goto done;
  }
  char path[1024], keep[1024];
  snprintf(keep, sizeof keep, "%s/keep_%s_%s.%s", out_dir, c->name, fc->label,
           strcmp(fc->format, "amass") == 0 || strcmp(fc->format, "tracker") == 0 ? "npz"
                                                                                  : fc->format);
  memcpy(floor_src, ms.data, ms.len);
  if (export_to_file(fd, m, &opts, keep, err) < 0)
    goto done; /* also warms the caches */
  for (int w = 0; w < 2; w++) {
    snprintf(path, sizeof path, "%s/warm_%d", out_dir, w);
    if (export_to_file(fd, m, &opts, path, err) < 0)
      goto done;
    unlink(path);
  }
  kx_mem_sink mem; /* reused, so only the first rep grows it */
  kx_mem_sink_init(&mem);
  for (int r = 0; r < reps; r++) {
    for (int k = 0; k < 2; k++) {
      int ours = k == r % 2;
      snprintf(path, sizeof path, "%s/%s_%s_%s_%d", out_dir, ours ? "ours" : "floor", c->name,
               fc->label, r);
      int64_t c0 = kxb_thread_cpu_ns(), t0 = kxb_now_ns();
      if ((ours ? export_to_file(fd, m, &opts, path, err)
                : write_plain(path, floor_src, ms.len, err)) < 0)
        goto done_mem;
      int64_t t1 = kxb_now_ns(), c1 = kxb_thread_cpu_ns();
      (ours ? t_file : t_floor)[r] = (double)(t1 - t0) * 1e-6;
      (ours ? c_file : c_floor)[r] = (double)(c1 - c0) * 1e-6;
      unlink(path);
    }
    mem.len = 0;
    mem.base.bytes = 0;
    int64_t c4 = kxb_thread_cpu_ns(), t4 = kxb_now_ns();
    if (fd->export_fn(m, &opts, &mem.base, err) < 0)
      goto done_mem;
    int64_t t5 = kxb_now_ns(), c5 = kxb_thread_cpu_ns();
    c_mem[r] = (double)(c5 - c4) * 1e-6;
    t_mem[r] = (double)(t5 - t4) * 1e-6;
  }
  /* before the medians, which sort the samples */
  double ratio = paired_ratio(t_file, t_floor, reps, pairs),
         ratio_cpu = paired_ratio(c_file, c_floor, reps, pairs);
  double ms_file = kxb_median(t_file, (size_t)reps), ms_floor = kxb_median(t_floor, (size_t)reps),
         ms_mem = kxb_median(t_mem, (size_t)reps), cpu_mem = kxb_median(c_mem, (size_t)reps),
         cpu_file = kxb_median(c_file, (size_t)reps), cpu_floor = kxb_median(c_floor, (size_t)reps);
  fprintf(out,
          "{\"kind\":\"export\",\"clip\":\"%s\",\"source\":\"%s\",\"frames\":%d,\"joints\":%d,"
          "\"format\":\"%s\",\"bytes\":%zu,\"ms\":%.4f,\"ms_floor\":%.4f,\"ms_mem\":%.4f,"
          "\"cpu_ms\":%.4f,\"cpu_ms_floor\":%.4f,\"cpu_ms_mem\":%.4f,\"floor_ratio\":%.4f,"
          "\"floor_ratio_cpu\":%.4f,\"reps\":%d,\"keep\":\"%s\"}\n",
          c->name, c->source, m->T, m->J, fc->label, ms.len, ms_file, ms_floor, ms_mem, cpu_file,
          cpu_floor, cpu_mem, ratio, ratio_cpu, reps, keep);
  fflush(out);
  rc = 0;
done_mem:
  kx_mem_sink_release(&mem);
done:
  free(floor_src);
  free(t_file);
  free(t_floor);
  free(t_mem);
  free(c_mem);
  free(c_file);
  free(c_floor);
  free(pairs);
  kx_mem_sink_release(&ms);
  return rc;
}

/* What every request pays before any exporter: validation and normalisation. */
static int bench_motion(const kxb_clip *c, int reps, FILE *out, kx_error *err) {
  double *t = calloc(2 * (size_t)reps, sizeof(double)), *cpu = t + reps;
  if (t == NULL)
    return kx_fail(err, KX_E_INTERNAL, "bench: out of memory");
  for (int r = 0; r < reps; r++) {
    kx_motion m;
    int64_t c0 = kxb_thread_cpu_ns(), t0 = kxb_now_ns();
    if (kxb_clip_motion(c, &m, err) < 0) {
      free(t);
      return -1;
    }
    int64_t t1 = kxb_now_ns(), c1 = kxb_thread_cpu_ns();
    kx_motion_free(&m);
    t[r] = (double)(t1 - t0) * 1e-6;
    cpu[r] = (double)(c1 - c0) * 1e-6;
  }
  fprintf(out,
          "{\"kind\":\"motion\",\"clip\":\"%s\",\"frames\":%d,\"input_joints\":%d,"
          "\"payload_bytes\":%zu,\"ms\":%.4f,\"cpu_ms\":%.4f,\"reps\":%d}\n",
          c->name, c->T, c->J, kxb_clip_payload_bytes(c), kxb_median(t, (size_t)reps),
          kxb_median(cpu, (size_t)reps), reps);
  fflush(out);
  free(t);
  return 0;
}

int kxb_run_export(const kxb_clip *clips, int n_clips, const char *out_dir, int reps,
                   const char *only, FILE *out, kx_error *err) {
  for (int i = 0; i < n_clips; i++) {
    const kxb_clip *c = &clips[i];
    if (bench_motion(c, reps, out, err) < 0)
      return -1;
    kx_motion m;
    if (kxb_clip_motion(c, &m, err) < 0)
      return -1;
    for (size_t k = 0; k < sizeof kxb_cases / sizeof kxb_cases[0]; k++) {
      if (only && strcmp(only, kxb_cases[k].label) != 0)
        continue;
      if (bench_case(c, &m, &kxb_cases[k], out_dir, reps, out, err) < 0) {
        kx_motion_free(&m);
        return -1;
      }
    }
    kx_motion_free(&m);
  }
  return 0;
}
