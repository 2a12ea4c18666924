/* SOMA 30 -> 77 (soma30.h): Kimodo's relaxed-hands pose with the 30 joints' rotations in
 * their slots, then the 77-joint globals and posed joints, frame by frame. */
#include "motion/soma30.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "motion/m3.h"
#include "motion/simd.h"

#if defined(__x86_64__) || defined(__i386__)
void kx_locals30_avx(const int *parents, int n, const int *slot, const float *g30, float *kimodo,
                     float *l77);
#endif

/* Kimodo's locals of one frame from 30 globals g30 (global_rots_to_local_rots: float32,
 * three terms summed left to right) in their 77-joint slots, the others those of l77. */
static void kimodo_locals(const kx_skeleton *in, const float *g30, const float *l77, float *out) {
  memcpy(out, l77, (size_t)kx_skeleton_get(KX_SKEL_SOMA77)->num_joints * 9 * sizeof(float));
  for (int j = 0; j < in->num_joints; j++) {
    const float *g = g30 + (size_t)j * 9, *a = in->parents[j] < 0 ? NULL : g30 + 9 * in->parents[j];
    float *o = out + (size_t)in->index_in_somaskel77[j] * 9;
    if (!a) {
      memcpy(o, g, 9 * sizeof(float));
      continue;
    }
    for (int i = 0; i < 3; i++)
      for (int k = 0; k < 3; k++)
        o[i * 3 + k] = (a[i] * g[k] + a[3 + i] * g[3 + k]) + a[6 + i] * g[6 + k];
  }
}

/* SOMA 30 -> 77 of frames [t0, t1): every frame starts from the relaxed-hands pose and
 * takes the 30 local rotations in their slots. Only the 30 locals are built: copied
 * straight from the payload, or (when only globals were sent) derived from them; 30-joint
 * globals are never needed. Frames are independent, so any split gives the same bits. */
typedef struct soma30_frames {
  const kx_skeleton *in;
  int T, chunks;
  const float *l30, *g30; /* one of them: l30 when given */
  int derive;             /* the 77-joint globals and posed joints too */
  kx_motion *m;
  float *kimodo; /* m->kimodo_local, writable */
} soma30_frames;

static void soma30_range(const soma30_frames *f, int t0, int t1) {
  const kx_skeleton *s77 = kx_skeleton_get(KX_SKEL_SOMA77), *in = f->in;
  const int J = s77->num_joints, Jin = in->num_joints;
  kx_motion *m = f->m;
  float *kimodo = f->kimodo;
  for (int t = t0; t < t1; t++) {
    float *l77 = m->local_rot_mats + (size_t)t * J * 9;
    memcpy(l77, s77->relaxed_hands_local, (size_t)J * 9 * sizeof(float));
#if defined(__x86_64__) || defined(__i386__)
    if (!f->l30 && kx_simd_avx()) { /* both kinds of locals in one pass, the same bits */
      float *k77 = kimodo + (size_t)t * J * 9;
      memcpy(k77, l77, (size_t)J * 9 * sizeof(float));
      kx_locals30_avx(in->parents, Jin, in->index_in_somaskel77, f->g30 + (size_t)t * Jin * 9, k77,
                      l77);
      continue;
    }
#endif
    if (kimodo)
      kimodo_locals(in, f->g30 + (size_t)t * Jin * 9, l77, kimodo + (size_t)t * J * 9);
    if (f->l30) {
      const float *l30 = f->l30 + (size_t)t * Jin * 9;
      for (int j = 0; j < Jin; j++)
        memcpy(l77 + (size_t)in->index_in_somaskel77[j] * 9, l30 + (size_t)j * 9,
               9 * sizeof(float));
      continue;
    }
    /* kx_motion_local_from_global on this frame, each result straight into its slot */
    const float *g30 = f->g30 + (size_t)t * Jin * 9;
    for (int j = 0; j < Jin; j++)
      m3_local_of(in->parents, g30, j, l77 + (size_t)in->index_in_somaskel77[j] * 9);
  }
  if (!f->derive)
    return;
  const size_t r0 = (size_t)t0 * J * 9;
  kx_motion_global_from_local(s77, t1 - t0, m->local_rot_mats + r0, m->global_rot_mats + r0);
  kx_motion_fk(s77, t1 - t0, m->global_rot_mats + r0, m->root_positions + (size_t)t0 * 3,
               m->posed_joints + (size_t)t0 * J * 3);
}

static void soma30_chunk(void *arg, int i) {
  const soma30_frames *f = arg;
  soma30_range(f, (int)((int64_t)f->T * i / f->chunks), (int)((int64_t)f->T * (i + 1) / f->chunks));
}

/* Chunks of at least this many frames, at most KX_SOMA30_CHUNKS of them: a chunk is worth
 * handing to another thread once it takes tens of microseconds. */
#define KX_SOMA30_CHUNK_FRAMES 16
#define KX_SOMA30_CHUNKS 8

/* The 77-joint arrays start 1 KiB into a page. The NPZ hands them to the kernel by reference
 * at file offsets ~176, ~353 and ~527 bytes past a page's start (mod 4 KiB, the members'
 * headers), and the kernel's copy into the page cache took ~10 % longer on this EPYC when a
 * source sits 64..2900 bytes before its destination within a page, off a cache line's
 * offset (4K aliasing, likely): from 1 KiB in, all three sources are 0.5-0.9 KiB after
 * theirs. *base is what to free. */
#define BLOCK_ARRAYS_AT 1024u
static float *alloc_block(size_t n_floats, void **base) {
  *base = NULL;
  if (n_floats > (SIZE_MAX - 2 * 4096) / sizeof(float))
    return NULL;
  size_t bytes = (BLOCK_ARRAYS_AT + n_floats * sizeof(float) + 4095) / 4096 * 4096;
  *base = aligned_alloc(4096, bytes);
  return *base ? (float *)(void *)((char *)*base + BLOCK_ARRAYS_AT) : NULL;
}

int kx_soma30_to_77(const kx_skeleton *in, int T, int frames_unused, const float *l30,
                    const float *g30, kx_motion_par_fn par, void *par_ctx, kx_motion *m) {
  const kx_skeleton *s77 = kx_skeleton_get(KX_SKEL_SOMA77);
  const int J = s77->num_joints;
  m->skel = s77;
  /* One allocation for the three arrays, which live and die together. Besides saving two
   * malloc calls, a block this size makes glibc keep such memory: freeing an mmap'd block
   * raises its mmap threshold to the block's size (and the trim threshold to twice that,
   * mallopt(3)), so from the second request on the arrays come from the heap again instead
   * of fresh pages, each a page fault (separate arrays stayed just above the thresholds they
   * raised and were faulted in anew on every request). */
  if (T < 1 || (size_t)T > SIZE_MAX / ((size_t)J * 30 * sizeof(float)))
    return -1;
  const size_t nrot = (size_t)T * J * 9, npos = (size_t)T * J * 3;
  float *block = alloc_block((l30 ? 2 : 3) * nrot + npos, &m->block);
  if (!block)
    return -1;
  m->local_rot_mats = block;
  m->global_rot_mats = block + nrot;
  m->posed_joints = block + 2 * nrot;
  float *kimodo = l30 ? NULL : block + 2 * nrot + npos;
  m->kimodo_local = kimodo;
  /* the exporters due read kimodo_local and the locals only */
  soma30_frames f = {.in = in,
                     .kimodo = kimodo,
                     .T = T,
                     .l30 = l30,
                     .g30 = g30,
                     .derive = !(frames_unused && kimodo),
                     .m = m};
  int chunks = T / KX_SOMA30_CHUNK_FRAMES;
  f.chunks = chunks < KX_SOMA30_CHUNKS ? chunks : KX_SOMA30_CHUNKS;
  if (par != NULL && f.chunks >= 2)
    par(par_ctx, f.chunks, soma30_chunk, &f);
  else
    soma30_range(&f, 0, T);
  return 0;
}
