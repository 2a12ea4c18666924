/* kx_bvh_kimodo_locals_block's AVX-512 build: bvh_lanes.h's chain 16 frames a block, one
 * frame a lane of one register, then every joint's angles from the lanes as
 * bvh_kimodo_avx.c's euler_v computes them for 8 (the same operations on each lane, no FMA:
 * the same floats), atan2 8 lanes a call (atan2v_avx512.h). Built with the AVX-512 flags
 * and called only where the CPU has them (bvh_kimodo.c). */
#include <stddef.h>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>

/* bvh_lanes.h's to_lanes by 16x16 transposes: 16 loads, 64 shuffles and 16 stores where
 * the plain loop has 256 scalar loads and stores (dst is aligned to 64 bytes) */
/* col[i] lane l = r[l] lane i: unpacks of 32 and 64 bits, then the 128-bit lanes */
static inline void transpose16(const __m512 r[16], __m512 col[16]) {
  __m512 t[16], u[16];
  for (int k = 0; k < 8; k++) {
    t[2 * k] = _mm512_unpacklo_ps(r[2 * k], r[2 * k + 1]);
    t[2 * k + 1] = _mm512_unpackhi_ps(r[2 * k], r[2 * k + 1]);
  }
  for (int k = 0; k < 4; k++) { /* u[4k + c] lane q: column 4q + c of rows 4k .. 4k+3 */
    const __m512d t0 = _mm512_castps_pd(t[4 * k]), t1 = _mm512_castps_pd(t[4 * k + 1]);
    const __m512d t2 = _mm512_castps_pd(t[4 * k + 2]), t3 = _mm512_castps_pd(t[4 * k + 3]);
    u[4 * k] = _mm512_castpd_ps(_mm512_unpacklo_pd(t0, t2));
    u[4 * k + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(t0, t2));
    u[4 * k + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(t1, t3));
    u[4 * k + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(t1, t3));
  }
  for (int c = 0; c < 4; c++) { /* column 4q + c */
    const __m512 v0 = _mm512_shuffle_f32x4(u[c], u[4 + c], 0x44);
    const __m512 v1 = _mm512_shuffle_f32x4(u[c], u[4 + c], 0xee);
    const __m512 v2 = _mm512_shuffle_f32x4(u[8 + c], u[12 + c], 0x44);
    const __m512 v3 = _mm512_shuffle_f32x4(u[8 + c], u[12 + c], 0xee);
    col[c] = _mm512_shuffle_f32x4(v0, v2, 0x88), col[4 + c] = _mm512_shuffle_f32x4(v0, v2, 0xdd);
    col[8 + c] = _mm512_shuffle_f32x4(v1, v3, 0x88),
            col[12 + c] = _mm512_shuffle_f32x4(v1, v3, 0xdd);
  }
}

/* bvh_lanes.h's to_lanes by 16x16 transposes: 16 loads, 64 shuffles and 16 stores where
 * the plain loop has 256 scalar loads and stores (dst is aligned to 64 bytes) */
static void to_lanes16(const float *src, size_t row, int n, void *dst) {
  const float *s[16];
  for (int l = 0; l < 16; l++) s[l] = src + (size_t)(l < n ? l : n - 1) * row;
  float *d = dst;
  for (size_t i0 = 0; i0 < row; i0 += 16) {
    const size_t w = row - i0 < 16 ? row - i0 : 16;
    const __mmask16 m = (__mmask16)((1u << w) - 1);
    __m512 r[16], col[16];
    for (int l = 0; l < 16; l++) r[l] = _mm512_maskz_loadu_ps(m, s[l] + i0);
    transpose16(r, col);
    for (size_t i = 0; i < w; i++) _mm512_store_ps(d + (i0 + i) * 16, col[i]);
  }
}
#define KX_BVH_TO_LANES to_lanes16
#endif

#define KX_BVH_LANES_N 16
#include "export/bvh_lanes.h"

#if defined(__x86_64__) || defined(__i386__)

#include "motion/atan2v_avx512.h"

void kx_bvh_kimodo_block_avx512(const kx_bvh_kimodo *k, int t0, int n, void *work, float *lp,
                                float *zyx);

void kx_bvh_kimodo_lines_avx512(const float *rows, const int *idx, int count, float *lines,
                                int stride);

/* kx_bvh_kimodo_lines (bvh_kimodo.h) by 16x16 transposes: 16 numbers of every lane a step */
void kx_bvh_kimodo_lines_avx512(const float *rows, const int *idx, int count, float *lines,
                                int stride) {
  for (int i0 = 0; i0 < count; i0 += 16) {
    const int w = count - i0 < 16 ? count - i0 : 16;
    __m512 r[16], col[16];
    for (int k = 0; k < 16; k++)
      r[k] = k < w ? _mm512_loadu_ps(rows + (size_t)idx[i0 + k] * 16) : _mm512_setzero_ps();
    transpose16(r, col);
    for (int l = 0; l < 16; l++) _mm512_storeu_ps(lines + (size_t)l * stride + i0, col[l]);
  }
}

static inline __m512 sel(__mmask16 mask, __m512 a, __m512 b) {
  return _mm512_mask_blend_ps(mask, b, a);
}

/* The rotation entries the angles take, a joint's 16 lanes: r00, r10, r20, r21, r22 */
#define KX_N_ENTRIES 5
/* Joints whose entries are made before their angles: every atan2 is an external call (SLEEF),
 * after which no vector register survives, so the calls come in a loop of their own that
 * keeps nothing in vector registers across them */
#define KX_EULER_GROUP 8

/* atan2 of 8 lanes (radians, rounded to float32) into out: y, x the entries' halves */
static inline void atan2_half(const float *y, const float *x, float *out) {
  _mm256_storeu_ps(out, kx_atan2f8_avx512(_mm512_cvtps_pd(_mm256_load_ps(y)),
                                          _mm512_cvtps_pd(_mm256_load_ps(x))));
}

/* Y's: atan2(-s, sqrt(max(0, 1 - s²))) of s = r20, in double */
static inline void atan2_y_half(const float *r20, float *out) {
  _mm256_storeu_ps(out, kx_atan2f8_y_avx512(_mm512_cvtps_pd(_mm256_load_ps(r20))));
}

/* The entries Z, Y, X are taken from (KX_N_ENTRIES) of the 16 rotations whose entries are
 * m[0..8], one a lane: quat_f's four candidates, the largest by masks (the first of equals,
 * as argmax), glm's mat3_cast. */
static inline void entries_v(const __m512 *m, float *e) {
  const __m512 m00 = m[0], m01 = m[1], m02 = m[2], m10 = m[3], m11 = m[4], m12 = m[5];
  const __m512 m20 = m[6], m21 = m[7], m22 = m[8];
  const __m512 one = _mm512_set1_ps(1.0f), zero = _mm512_setzero_ps();
  const __m512 x[4] = {_mm512_add_ps(_mm512_add_ps(_mm512_add_ps(one, m00), m11), m22),
                       _mm512_sub_ps(_mm512_sub_ps(_mm512_add_ps(one, m00), m11), m22),
                       _mm512_sub_ps(_mm512_add_ps(_mm512_sub_ps(one, m00), m11), m22),
                       _mm512_add_ps(_mm512_sub_ps(_mm512_sub_ps(one, m00), m11), m22)};
  __m512 a[4];
  for (int i = 0; i < 4; i++)
    a[i] = sel(_mm512_cmp_ps_mask(x[i], zero, _CMP_GT_OQ), _mm512_sqrt_ps(x[i]), zero);
  __m512 best = a[0];
  for (int i = 1; i < 4; i++) best = sel(_mm512_cmp_ps_mask(a[i], best, _CMP_GT_OQ), a[i], best);
  __mmask16 is[4], left = 0xffff;
  for (int i = 0; i < 4; i++) {
    is[i] = left & _mm512_cmp_ps_mask(a[i], best, _CMP_EQ_OQ);
    left &= (__mmask16)~is[i];
  }
  const __m512 tenth = _mm512_set1_ps(0.1f);
  const __m512 d = _mm512_mul_ps(_mm512_set1_ps(2.0f),
                                 sel(_mm512_cmp_ps_mask(best, tenth, _CMP_GT_OQ), best, tenth));
  const __m512 A = _mm512_sub_ps(m21, m12), B = _mm512_sub_ps(m02, m20),
               C = _mm512_sub_ps(m10, m01);
  const __m512 D = _mm512_add_ps(m10, m01), E = _mm512_add_ps(m02, m20),
               F = _mm512_add_ps(m12, m21);
  __m512 s[4];
  for (int i = 0; i < 4; i++) s[i] = _mm512_mul_ps(a[i], a[i]);
#define KX_PICK(c0, c1, c2, c3) sel(is[0], c0, sel(is[1], c1, sel(is[2], c2, c3)))
  const __m512 w = _mm512_div_ps(KX_PICK(s[0], A, B, C), d);
  const __m512 qx = _mm512_div_ps(KX_PICK(A, s[1], D, E), d);
  const __m512 qy = _mm512_div_ps(KX_PICK(B, D, s[2], F), d);
  const __m512 qz = _mm512_div_ps(KX_PICK(C, E, F, s[3]), d);
#undef KX_PICK
  const __m512 two = _mm512_set1_ps(2.0f);
  const __m512 r00 = _mm512_sub_ps(
      one, _mm512_mul_ps(two, _mm512_add_ps(_mm512_mul_ps(qy, qy), _mm512_mul_ps(qz, qz))));
  const __m512 r10 = _mm512_mul_ps(two, _mm512_add_ps(_mm512_mul_ps(qx, qy), _mm512_mul_ps(w, qz)));
  const __m512 r20 = _mm512_mul_ps(two, _mm512_sub_ps(_mm512_mul_ps(qx, qz), _mm512_mul_ps(w, qy)));
  const __m512 r21 = _mm512_mul_ps(two, _mm512_add_ps(_mm512_mul_ps(qy, qz), _mm512_mul_ps(w, qx)));
  const __m512 r22 = _mm512_sub_ps(
      one, _mm512_mul_ps(two, _mm512_add_ps(_mm512_mul_ps(qx, qx), _mm512_mul_ps(qy, qy))));
  _mm512_store_ps(e, r00);
  _mm512_store_ps(e + 16, r10);
  _mm512_store_ps(e + 32, r20);
  _mm512_store_ps(e + 48, r21);
  _mm512_store_ps(e + 64, r22);
}

void kx_bvh_kimodo_block_avx512(const kx_bvh_kimodo *k, int t0, int n, void *work, float *lp,
                                float *zyx) {
  const kx_vf *lanes = kx_bvh_lanes_block(k, t0, n, work, lp);
  float e[KX_EULER_GROUP * KX_N_ENTRIES * 16] __attribute__((aligned(64)));
  for (int j0 = 0; j0 < k->J; j0 += KX_EULER_GROUP) { /* zyx [J·3][16]: lane-major */
    const int g = k->J - j0 < KX_EULER_GROUP ? k->J - j0 : KX_EULER_GROUP;
    for (int i = 0; i < g; i++) {
      __m512 v[9];
      for (int c = 0; c < 9; c++) v[c] = (__m512)lanes[9 * (j0 + i) + c];
      entries_v(v, e + i * KX_N_ENTRIES * 16);
    }
    for (int i = 0; i < g * 2; i++) { /* half h of joint j0 + i/2: Z, Y, X */
      const float *r = e + (i / 2) * KX_N_ENTRIES * 16 + (i % 2) * 8;
      float *z = zyx + (size_t)(3 * (j0 + i / 2)) * 16 + (i % 2) * 8;
      atan2_half(r + 16, r, z);           /* Z: atan2(r10, r00) */
      atan2_y_half(r + 32, z + 16);       /* Y */
      atan2_half(r + 48, r + 64, z + 32); /* X: atan2(r21, r22) */
    }
    const __m512 deg = _mm512_set1_ps(57.295779513082320876798154814105f);
    for (float *z = zyx + (size_t)3 * j0 * 16; z < zyx + (size_t)3 * (j0 + g) * 16; z += 16)
      _mm512_storeu_ps(z, _mm512_mul_ps(_mm512_loadu_ps(z), deg)); /* glm::degrees, float32 */
  }
}
#endif
