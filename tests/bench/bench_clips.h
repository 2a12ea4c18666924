/* The benchmark's motions: Kimodo example clips (tests/data/examples) cut or tiled to a
 * frame count, and a synthetic SMPL-X clip. Each clip is held as the arrays a client pushes
 * and can be turned into a kx_motion through the daemon's own request path. */
#ifndef KX_BENCH_CLIPS_H
#define KX_BENCH_CLIPS_H

#include "kxclient.h"
#include "motion/motion.h"

#define KXB_MAX_ARRAYS 8

typedef struct kxb_clip {
  char name[32];        /* "soma150", ... */
  char source[96];      /* example folder or "synthetic" */
  const char *skeleton; /* as in the request */
  int T, J;
  int n_arrays;
  kx_client_array arrays[KXB_MAX_ARRAYS]; /* data malloc'd, owned by the clip */
} kxb_clip;

/* Loads <data>/examples/<example>/motion.npz and keeps every array's first T frames, tiling
 * the clip (played again from frame 0) when it is shorter. */
int kxb_clip_from_example(const char *data_dir, const char *example, const char *name,
                          const char *skeleton, int T, kxb_clip *c, kx_error *err);
/* A somaskel77 clip in which every joint moves every frame: `base`'s (a SOMA 30 clip)
 * normalised local rotations, each turned by a small rotation that changes per frame and
 * joint. Pushed as local_rot_mats + root_positions. (A SOMA 30 clip on 77 joints has 47
 * hand joints at a constant pose, which the BVH exporter writes once.) */
int kxb_clip_soma77_moving(const kxb_clip *base, const char *name, kxb_clip *c, kx_error *err);
/* A smooth synthetic SMPL-X (smplx22) clip: local_rot_mats and root_positions. */
int kxb_clip_smplx(const char *name, int T, kxb_clip *c, kx_error *err);
void kxb_clip_free(kxb_clip *c);
size_t kxb_clip_payload_bytes(const kxb_clip *c);

/* The normalised motion the daemon would build for this clip (sample 0). */
int kxb_clip_motion(const kxb_clip *c, kx_motion *m, kx_error *err);

#endif
