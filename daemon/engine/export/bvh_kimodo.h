/* Kimodo's BVH angles, computed as Kimodo computes them: in float32, step by step, so the
 * text it prints comes out (bvh.c's default, bvh_euler "wrapped"). */
#ifndef KX_BVH_KIMODO_H
#define KX_BVH_KIMODO_H

#include "motion/motion.h"

/* One motion's fixed inputs of the chain. */
typedef struct kx_bvh_kimodo {
  int J;
  const int *parents;
  const float (*S)[9]; /* T-pose offsets per joint (bones_seed); NULL: none (standard_tpose) */
  /* 1: local rotations from the global ones (generate.py), 0: the local ones as stored
   * (kimodo_convert) */
  int from_globals;
  const float *local;  /* [T,J,3,3] Kimodo's float32 locals */
  const float *global; /* [T,J,3,3]; NULL: FK of local in float32 (from_globals only) */
} kx_bvh_kimodo;

/* Frame t's local rotations in the BVH's rest frame, lp [J,9], as Kimodo has them before
 * its quaternions: (generate.py: L = G[parent]ᵀ·G), then for bones_seed
 * G = FK(L), G' = G·S, L' = G'[parent]ᵀ·G'; every product in float32. work: [2·J·9]. */
void kx_bvh_kimodo_locals(const kx_bvh_kimodo *k, int t, float *work, float *lp);

/* Frames per block of kx_bvh_kimodo_locals_block, at most. */
#define KX_BVH_KIMODO_LANES 16

/* Bytes of the work space kx_bvh_kimodo_locals_block needs for J joints; it must be aligned
 * to 64 bytes. */
size_t kx_bvh_kimodo_block_work(int J);

/* kx_bvh_kimodo_locals of frames t0 .. t0+n-1 (1 <= n <= KX_BVH_KIMODO_LANES) at once, the
 * same bits: lp [n][J·9] (16 frames a step with AVX-512, else 8). It also writes every
 * joint's kx_bvh_kimodo_euler angles from the lanes on the AVX paths: returns 1 for zyx
 * [n][J][3] (AVX), 2 for zyx [J·3][KX_BVH_KIMODO_LANES], angle c of joint j of frame t0 + l
 * at zyx[(3j + c)·KX_BVH_KIMODO_LANES + l] (AVX-512, lanes beyond n repeating frame n-1),
 * 0 when zyx is untouched. With AVX-512 (kx_simd_avx512) lp may be NULL: the angles only. */
int kx_bvh_kimodo_locals_block(const kx_bvh_kimodo *k, int t0, int n, void *work, float *lp,
                               float *zyx);

/* A block's lines of numbers from its lane-major rows [R][KX_BVH_KIMODO_LANES]:
 * lines[l·stride + i] = rows[idx[i]·KX_BVH_KIMODO_LANES + l] for i < count and every lane l
 * (with AVX-512 by 16x16 transposes); stride is a multiple of 16 and at least count (each
 * line's tail up to it may be written). */
void kx_bvh_kimodo_lines(const float *rows, const int *idx, int count, float *lines, int stride);

/* Global rotations of T frames of Kimodo's float32 locals by FK in float32 (batch_rigid_
 * transform), as Kimodo's model output holds them: what a client sends for a motion with
 * kimodo_local, so the daemon's BVH (from the globals) is the one the file itself gives. */
void kx_bvh_kimodo_globals(const int *parents, int J, int T, const float *local, float *global);

/* Z, Y, X in degrees (float32) of n rotations lp [n,9]: torch's matrix_to_quaternion, glm's
 * mat3_cast, then atan2 in double of the float32 entries, back to float32, times 180/π in
 * float32. */
void kx_bvh_kimodo_euler(const float *lp, int n, float *zyx);

#endif
