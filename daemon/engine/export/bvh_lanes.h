/* The float32 chain of bvh_kimodo.c over a block of frames, one vector lane per frame; a
 * header of static functions, built three times: in bvh_kimodo.c for the target's baseline
 * (SSE2 on x86-64) and in bvh_kimodo_avx.c with -mavx (8 lanes in one register), and with
 * KX_BVH_LANES_N 16 in bvh_kimodo_avx512.c (16 in one register). Not FMA: each lane's
 * products and sums are the scalar chain's, so the same bits. */
#ifndef KX_BVH_LANES_H
#define KX_BVH_LANES_H

#include <string.h>

#include "export/bvh_kimodo.h"

/* frames a block: 8, or 16 where the includer says so (at most KX_BVH_KIMODO_LANES) */
#ifndef KX_BVH_LANES_N
#define KX_BVH_LANES_N 8
#endif

/* GCC's vector extension (clang has it too), lowered to what the target has. */
typedef float kx_vf __attribute__((vector_size(4 * KX_BVH_LANES_N)));

/* out = a·b, 9 vectors each (a 3x3 matrix per lane) */
static inline __attribute__((always_inline)) void mul_v(const kx_vf *a, const kx_vf *b,
                                                        kx_vf *out) {
  for (int i = 0; i < 3; i++) {
    const kx_vf a0 = a[i * 3], a1 = a[i * 3 + 1], a2 = a[i * 3 + 2];
    for (int c = 0; c < 3; c++) out[i * 3 + c] = (a0 * b[c] + a1 * b[3 + c]) + a2 * b[6 + c];
  }
}

/* out = aᵀ·b */
static inline __attribute__((always_inline)) void mul_tn_v(const kx_vf *a, const kx_vf *b,
                                                           kx_vf *out) {
  for (int i = 0; i < 3; i++) {
    const kx_vf a0 = a[i], a1 = a[3 + i], a2 = a[6 + i];
    for (int c = 0; c < 3; c++) out[i * 3 + c] = (a0 * b[c] + a1 * b[3 + c]) + a2 * b[6 + c];
  }
}

/* out = a·s, s the same float32 matrix in every lane */
static inline __attribute__((always_inline)) void mul_vs(const kx_vf *a, const float *s,
                                                         kx_vf *out) {
  for (int i = 0; i < 3; i++) {
    const kx_vf a0 = a[i * 3], a1 = a[i * 3 + 1], a2 = a[i * 3 + 2];
    for (int c = 0; c < 3; c++) out[i * 3 + c] = (a0 * s[c] + a1 * s[3 + c]) + a2 * s[6 + c];
  }
}

static inline void locals_v(const int *parents, int J, const kx_vf *g, kx_vf *l) {
  for (int j = 0; j < J; j++) {
    if (parents[j] < 0)
      memcpy(l + 9 * j, g + 9 * j, 9 * sizeof *l);
    else
      mul_tn_v(g + 9 * parents[j], g + 9 * j, l + 9 * j);
  }
}

static inline void globals_v(const int *parents, int J, const kx_vf *l, kx_vf *g) {
  for (int j = 0; j < J; j++) {
    if (parents[j] < 0)
      memcpy(g + 9 * j, l + 9 * j, 9 * sizeof *g);
    else
      mul_v(g + 9 * parents[j], l + 9 * j, g + 9 * j);
  }
}

/* [n frames][J·9] floats into lanes (the last frame repeated in the lanes beyond n); an
 * includer may bring its own (KX_BVH_TO_LANES: transposes) */
static inline void to_lanes(const float *src, size_t row, int n, kx_vf *dst) {
#ifdef KX_BVH_TO_LANES
  KX_BVH_TO_LANES(src, row, n, dst);
  return;
#endif
  float *d = (float *)dst;
  for (int l = 0; l < KX_BVH_LANES_N; l++) {
    const float *s = src + (size_t)(l < n ? l : n - 1) * row;
    for (size_t i = 0; i < row; i++) d[i * KX_BVH_LANES_N + l] = s[i];
  }
}

static inline void from_lanes(const kx_vf *src, size_t row, int n, float *dst) {
  const float *s = (const float *)src;
  for (int l = 0; l < n; l++) {
    float *d = dst + (size_t)l * row;
    for (size_t i = 0; i < row; i++) d[i] = s[i * KX_BVH_LANES_N + l];
  }
}

/* Fills lp (unless NULL) and returns the lanes holding it (9 vectors a joint), valid until
 * work is reused. */
static inline const kx_vf *kx_bvh_lanes_block(const kx_bvh_kimodo *k, int t0, int n, void *work,
                                              float *lp) {
  const int J = k->J;
  const size_t row = (size_t)J * 9;
  kx_vf *a = work, *b = a + row, *c = b + row;
  const kx_vf *L = a;
  if (!k->from_globals || !k->global) /* else a is only scratch below */
    to_lanes(k->local + (size_t)t0 * row, row, n, a);
  if (k->from_globals) {
    const kx_vf *G = b;
    if (k->global)
      to_lanes(k->global + (size_t)t0 * row, row, n, b);
    else
      globals_v(k->parents, J, a, b);
    locals_v(k->parents, J, G, c);
    L = c;
  }
  if (!k->S) {
    if (lp)
      from_lanes(L, row, n, lp);
    return L;
  }
  kx_vf *g = L == a ? b : a, *gs = L == a ? c : b; /* the two not holding L */
  globals_v(k->parents, J, L, g);
  for (int j = 0; j < J; j++) mul_vs(g + 9 * j, k->S[j], gs + 9 * j);
  kx_vf *out = g; /* g is no longer needed */
  locals_v(k->parents, J, gs, out);
  if (lp)
    from_lanes(out, row, n, lp);
  return out;
}

#endif
