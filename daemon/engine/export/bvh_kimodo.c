/* Kimodo's BVH angles in float32. Each step rounds where Kimodo's tensors round (torch and
 * glm on float32, every operation correctly rounded), so the angles are Kimodo's to the
 * bit, not just within float32 noise: its text then prints the same digits. Products sum
 * their three terms left to right, as torch's CPU matmul of 3x3 float32 does; nothing here
 * may be contracted to FMA (the build has no FMA target flags). */
#include "export/bvh_kimodo.h"

#include <math.h>
#include <string.h>

#include "export/bvh_lanes.h"
#include "motion/atan2v.h"
#include "motion/simd.h"

/* out = a·b, float32; written out and inlined (the loops' calls were a quarter of the
 * export), the sums' order unchanged */
static inline __attribute__((always_inline)) void mul_f(const float *a, const float *b,
                                                        float *out) {
#define KX_ROW(i)                                                    \
  do {                                                               \
    const float a0 = a[i * 3], a1 = a[i * 3 + 1], a2 = a[i * 3 + 2]; \
    out[i * 3 + 0] = (a0 * b[0] + a1 * b[3]) + a2 * b[6];            \
    out[i * 3 + 1] = (a0 * b[1] + a1 * b[4]) + a2 * b[7];            \
    out[i * 3 + 2] = (a0 * b[2] + a1 * b[5]) + a2 * b[8];            \
  } while (0)
  KX_ROW(0);
  KX_ROW(1);
  KX_ROW(2);
#undef KX_ROW
}

/* out = aᵀ·b, float32 */
static inline __attribute__((always_inline)) void mul_tn_f(const float *a, const float *b,
                                                           float *out) {
#define KX_ROW(i)                                         \
  do {                                                    \
    const float a0 = a[i], a1 = a[3 + i], a2 = a[6 + i];  \
    out[i * 3 + 0] = (a0 * b[0] + a1 * b[3]) + a2 * b[6]; \
    out[i * 3 + 1] = (a0 * b[1] + a1 * b[4]) + a2 * b[7]; \
    out[i * 3 + 2] = (a0 * b[2] + a1 * b[5]) + a2 * b[8]; \
  } while (0)
  KX_ROW(0);
  KX_ROW(1);
  KX_ROW(2);
#undef KX_ROW
}

/* local from global over one frame (global_rots_to_local_rots): the root as it is */
static void locals_of(const int *parents, int J, const float *g, float *l) {
  for (int j = 0; j < J; j++) {
    if (parents[j] < 0)
      memcpy(l + 9 * j, g + 9 * j, 9 * sizeof(float));
    else
      mul_tn_f(g + 9 * parents[j], g + 9 * j, l + 9 * j);
  }
}

/* FK of rotations over one frame; parents come before their children */
static void globals_of(const int *parents, int J, const float *l, float *g) {
  for (int j = 0; j < J; j++) {
    if (parents[j] < 0)
      memcpy(g + 9 * j, l + 9 * j, 9 * sizeof(float));
    else
      mul_f(g + 9 * parents[j], l + 9 * j, g + 9 * j);
  }
}

void kx_bvh_kimodo_globals(const int *parents, int J, int T, const float *local, float *global) {
  for (int t = 0; t < T; t++)
    globals_of(parents, J, local + (size_t)t * J * 9, global + (size_t)t * J * 9);
}

void kx_bvh_kimodo_locals(const kx_bvh_kimodo *k, int t, float *work, float *lp) {
  const int J = k->J;
  const size_t row = (size_t)J * 9;
  float *g = work, *l = work + row;
  const float *L = k->local + (size_t)t * row;
  if (k->from_globals) {
    const float *G = k->global ? k->global + (size_t)t * row : NULL;
    if (!G) {
      globals_of(k->parents, J, L, g);
      G = g;
    }
    locals_of(k->parents, J, G, l);
    L = l;
  }
  if (!k->S) {
    memcpy(lp, L, row * sizeof(float));
    return;
  }
  /* from_standard_tpose: G = FK(L), G' = G·S (into l, L is no longer needed once g is) */
  globals_of(k->parents, J, L, g);
  for (int j = 0; j < J; j++) mul_f(g + 9 * j, k->S[j], l + 9 * j);
  locals_of(k->parents, J, l, lp);
}

size_t kx_bvh_kimodo_block_work(int J) { return 3 * (size_t)J * 9 * 4 * KX_BVH_KIMODO_LANES; }

#if defined(__x86_64__) || defined(__i386__)
void kx_bvh_kimodo_block_avx(const kx_bvh_kimodo *k, int t0, int n, void *work, float *lp,
                             float *zyx);
void kx_bvh_kimodo_block_avx512(const kx_bvh_kimodo *k, int t0, int n, void *work, float *lp,
                                float *zyx);
#define KX_BVH_AVX 1
#endif

int kx_bvh_kimodo_locals_block(const kx_bvh_kimodo *k, int t0, int n, void *work, float *lp,
                               float *zyx) {
#ifdef KX_BVH_AVX
  if (kx_simd_avx512()) { /* bvh_kimodo_avx512.c: 16 frames in one step */
    kx_bvh_kimodo_block_avx512(k, t0, n, work, lp, zyx);
    return 2;
  }
#endif
  const size_t row = (size_t)k->J * 9;
  for (int s = 0; s < n; s += KX_BVH_LANES_N) { /* 8 frames a step */
    const int m = n - s < KX_BVH_LANES_N ? n - s : KX_BVH_LANES_N;
#ifdef KX_BVH_AVX
    if (kx_simd_avx()) {
      kx_bvh_kimodo_block_avx(k, t0 + s, m, work, lp + (size_t)s * row, zyx + (size_t)s * k->J * 3);
      continue;
    }
#endif
    kx_bvh_lanes_block(k, t0 + s, m, work, lp + (size_t)s * row);
  }
#ifdef KX_BVH_AVX
  if (kx_simd_avx())
    return 1;
#endif
  (void)zyx;
  return 0;
}

#ifdef KX_BVH_AVX
void kx_bvh_kimodo_lines_avx512(const float *rows, const int *idx, int count, float *lines,
                                int stride);
#endif

void kx_bvh_kimodo_lines(const float *rows, const int *idx, int count, float *lines, int stride) {
#ifdef KX_BVH_AVX
  if (kx_simd_avx512()) {
    kx_bvh_kimodo_lines_avx512(rows, idx, count, lines, stride);
    return;
  }
#endif
  for (int l = 0; l < KX_BVH_KIMODO_LANES; l++)
    for (int i = 0; i < count; i++)
      lines[(size_t)l * stride + i] = rows[(size_t)idx[i] * KX_BVH_KIMODO_LANES + l];
}

/* torch's matrix_to_quaternion (w, x, y, z): of the four candidates, the one whose
 * |component| is largest (the first of equals, as argmax), divided by 2·max(that, 0.1) */
static void quat_f(const float *m, float *q) {
  const float m00 = m[0], m01 = m[1], m02 = m[2], m10 = m[3], m11 = m[4], m12 = m[5];
  const float m20 = m[6], m21 = m[7], m22 = m[8];
  const float x[4] = {((1.0f + m00) + m11) + m22, ((1.0f + m00) - m11) - m22,
                      ((1.0f - m00) + m11) - m22, ((1.0f - m00) - m11) + m22};
  float a[4];
  int best = 0;
  for (int i = 0; i < 4; i++) {
    a[i] = x[i] > 0.0f ? sqrtf(x[i]) : 0.0f;
    if (a[i] > a[best])
      best = i;
  }
  const float d = 2.0f * (a[best] > 0.1f ? a[best] : 0.1f);
  float c[4];
  switch (best) {
  case 0:
    c[0] = a[0] * a[0], c[1] = m21 - m12, c[2] = m02 - m20, c[3] = m10 - m01;
    break;
  case 1:
    c[0] = m21 - m12, c[1] = a[1] * a[1], c[2] = m10 + m01, c[3] = m02 + m20;
    break;
  case 2:
    c[0] = m02 - m20, c[1] = m10 + m01, c[2] = a[2] * a[2], c[3] = m12 + m21;
    break;
  default:
    c[0] = m10 - m01, c[1] = m20 + m02, c[2] = m21 + m12, c[3] = a[3] * a[3];
    break;
  }
  for (int i = 0; i < 4; i++) q[i] = c[i] / d;
}

#define KX_CHUNK 64

static void euler_chunk(const float *lp, int n, float *zyx) {
  double ya[3 * KX_CHUNK + 3], xa[3 * KX_CHUNK + 3], ang[3 * KX_CHUNK + 3];
  for (int i = 0; i < n; i++) {
    float q[4];
    quat_f(lp + 9 * i, q);
    const float w = q[0], x = q[1], y = q[2], z = q[3];
    /* glm's mat3_cast, the entries the angles read (row, column) */
    const float r00 = 1.0f - 2.0f * (y * y + z * z), r10 = 2.0f * (x * y + w * z);
    const float r20 = 2.0f * (x * z - w * y), r21 = 2.0f * (y * z + w * x);
    const float r22 = 1.0f - 2.0f * (x * x + y * y);
    const double s = (double)r20, c2 = 1.0 - s * s;
    ya[3 * i] = (double)r10, xa[3 * i] = (double)r00;              /* Z */
    ya[3 * i + 1] = -s, xa[3 * i + 1] = sqrt(c2 > 0.0 ? c2 : 0.0); /* Y */
    ya[3 * i + 2] = (double)r21, xa[3 * i + 2] = (double)r22;      /* X */
  }
  int pairs = 3 * n;
  for (; pairs % 4; pairs++) /* whole vectors: no tail on the slower scalar path */
    ya[pairs] = 0.0, xa[pairs] = 1.0;
  kx_atan2v(ya, xa, ang, (size_t)pairs);
  /* glm::degrees in float32 */
  for (int i = 0; i < 3 * n; i++) zyx[i] = (float)ang[i] * 57.295779513082320876798154814105f;
}

#ifdef KX_BVH_AVX
void kx_bvh_kimodo_euler8_avx(const float *lp, int n, float *zyx);
#endif

void kx_bvh_kimodo_euler(const float *lp, int n, float *zyx) {
#ifdef KX_BVH_AVX
  if (kx_simd_avx()) { /* the same floats (bvh_kimodo_avx.c) */
    kx_bvh_kimodo_euler8_avx(lp, n, zyx);
    return;
  }
#endif
  for (int k = 0; k < n; k += KX_CHUNK)
    euler_chunk(lp + 9 * k, n - k < KX_CHUNK ? n - k : KX_CHUNK, zyx + 3 * k);
}
