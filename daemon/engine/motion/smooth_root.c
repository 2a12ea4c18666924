/* smooth_root_pos as Kimodo's kimodo/motion_rep/smooth_root.py computes it: y unchanged, the
 * ground-plane (x, z) path smoothed as one 2-D signal by a multigrid ADMM smoother that keeps
 * each frame within 0.06 m of the root (no position weight, over-relaxation 1.8, 500
 * iterations per level, penalty ‖A x‖² with A the second difference). The system matrix
 * AᵀA + ρI is symmetric positive definite with two bands, so LAPACK's banded Cholesky
 * (dpbtrf) is factored once per level and every iteration solves in O(n) (band_solve).
 *
 * Kimodo's level loop interpolates once more after the finest level (stride 1 to "stride 0"),
 * which replaces each frame by the mean of it and the next, the last extrapolated first; that
 * is part of its definition and kept here. */
#include <lapack.h> /* LAPACK's own dpbtrf: LAPACKE's wrapper library cost 2,564 relocations
                     * at every start */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "motion/derive.h"
#include "motion/simd.h"
#include "motion/smooth_root_avx.h"

#define MARGIN KX_SMOOTH_MARGIN
#define OVERRELAX KX_SMOOTH_OVERRELAX
#define ADMM_ITERS 500

/* M = AᵀA + ρI in LAPACK upper band storage (kd = 2, column-major, ldab = 3). */
static double build_band(int n, double *ab) {
  memset(ab, 0, sizeof(double) * 3 * (size_t)n);
  static const double c[3] = {-1.0, 2.0, -1.0};
  for (int r = 1; r < n - 1; r++) /* row r of A: -1 2 -1 at columns r-1, r, r+1 */
    for (int a = 0; a < 3; a++)
      for (int b = a; b < 3; b++) {
        int i = r - 1 + a, j = r - 1 + b; /* i <= j */
        ab[(size_t)(2 + i - j) + (size_t)j * 3] += c[a] * c[b];
      }
  double diag_max = 0.0;
  for (int j = 0; j < n; j++) diag_max = fmax(diag_max, fabs(ab[2 + (size_t)j * 3]));
  double rho = 0.25 * sqrt(diag_max);
  for (int j = 0; j < n; j++) ab[2 + (size_t)j * 3] += rho;
  return rho;
}

/* UᵀU x = b on dpbtrf's factor (kd = 2) is two recurrences, each row
 * y[j] = b[j]/U(j,j) - (U(j-2,j)/U(j,j)) y[j-2] - (U(j-1,j)/U(j,j)) y[j-1] and back
 * x[j] = y[j]/U(j,j) - (U(j,j+1)/U(j,j)) x[j+1] - (U(j,j+2)/U(j,j)) x[j+2], with the
 * quotients made once per level. Each iteration's solve is a chain through all n points
 * twice, 2,000 times per clip, so the chain bounds the smoother: BLOCK rows are taken per
 * step, each as r + P y[j-2] + Q y[j-1] with r the row's part from b (a chain within the
 * block that need not wait for the step before) and P, Q made once per level. The doubles
 * differ from dpbtrs's in their last bits; the float32 smooth_root_pos came out the same
 * on every clip tried (tests/bench/README.md). */
enum { K_INV, K_M2, K_M1, K_P1, K_P2, K_FP, K_FQ, K_BP, K_BQ, K_ROW };
#define BLOCK 4 /* 4 rows a step: 0.64 -> 0.58 ms a clip; 6 or 8 are slower again */

/* A block's P and Q for rows j0, j0 + dir, ...: the row recurrence y_i = b_i - a2_i y_{i-2}
 * - a1_i y_{i-1} run on the coefficients of y_{-2} and y_{-1}. */
static void block_coeffs(double *c, int j0, int dir, int a2, int a1, int kp, int kq) {
  double P2 = 1.0, P1 = 0.0, Q2 = 0.0, Q1 = 1.0;
  for (int i = 0; i < BLOCK; i++) {
    double *k = c + K_ROW * (size_t)(j0 + dir * i);
    const double P = -k[a2] * P2 - k[a1] * P1, Q = -k[a2] * Q2 - k[a1] * Q1;
    k[kp] = P, k[kq] = Q;
    P2 = P1, P1 = P, Q2 = Q1, Q1 = Q;
  }
}

static void band_coeffs(int n, const double *ab, double *c) {
  for (int j = 0; j < n; j++) {
    const double inv = 1.0 / ab[2 + 3 * (size_t)j];
    double *k = c + K_ROW * (size_t)j;
    k[K_INV] = inv;
    k[K_M2] = ab[3 * (size_t)j] * inv;
    k[K_M1] = ab[1 + 3 * (size_t)j] * inv;
    k[K_P1] = j + 1 < n ? ab[1 + 3 * (size_t)(j + 1)] * inv : 0.0;
    k[K_P2] = j + 2 < n ? ab[3 * (size_t)(j + 2)] * inv : 0.0;
    k[K_FP] = k[K_FQ] = k[K_BP] = k[K_BQ] = 0.0;
  }
  for (int j = 0; j + BLOCK - 1 < n; j += BLOCK) block_coeffs(c, j, 1, K_M2, K_M1, K_FP, K_FQ);
  for (int j = n - 1; j - BLOCK + 1 >= 0; j -= BLOCK)
    block_coeffs(c, j, -1, K_P2, K_P1, K_BP, K_BQ);
}

/* A point's x and z as the two lanes of one vector (GCC's vector extension): each lane's
 * operations are the scalar ones in the same order, so the same bits in half the
 * instructions. The two lanes are the two independent chains of each solve. */
typedef double v2d __attribute__((vector_size(16)));

/* One substitution over rows first, first + dir, ... (n of them), with the quotients a2, a1
 * of the two rows before and the blocks' kp, kq. */
static inline void sweep(int n, const double *c, v2d *x, int first, int dir, int a2, int a1, int kp,
                         int kq) {
  v2d p1 = {0.0, 0.0}, p2 = {0.0, 0.0}; /* the last two rows solved */
  int i = 0, j = first;
  for (; i + BLOCK - 1 < n; i += BLOCK, j += BLOCK * dir) {
    v2d r[BLOCK];
    const double *k[BLOCK];
    for (int b = 0; b < BLOCK; b++) k[b] = c + K_ROW * (size_t)(j + b * dir);
    r[0] = x[j] * k[0][K_INV];
    r[1] = x[j + dir] * k[1][K_INV] - k[1][a1] * r[0];
    for (int b = 2; b < BLOCK; b++)
      r[b] = x[j + b * dir] * k[b][K_INV] - k[b][a2] * r[b - 2] - k[b][a1] * r[b - 1];
    for (int b = 0; b < BLOCK; b++) x[j + b * dir] = r[b] + k[b][kp] * p2 + k[b][kq] * p1;
    p2 = x[j + (BLOCK - 2) * dir], p1 = x[j + (BLOCK - 1) * dir];
  }
  for (; i < n; i++, j += dir) {
    const double *k = c + K_ROW * (size_t)j;
    const v2d v = x[j] * k[K_INV] - k[a2] * p2 - k[a1] * p1;
    x[j] = v;
    p2 = p1, p1 = v;
  }
}

static void band_solve(int n, const double *c, v2d *x) {
  sweep(n, c, x, 0, 1, K_M2, K_M1, K_FP, K_FQ);
  sweep(n, c, x, n - 1, -1, K_P2, K_P1, K_BP, K_BQ);
}

void kx_smooth_project_scalar(int n, const double *t, double *u, double *x, double rho,
                              double inside) {
  const v2d *tv = (const v2d *)t;
  v2d *uv = (v2d *)u, *xv = (v2d *)x;
  for (int k = 0; k < n; k++) {
    const v2d d = xv[k] + uv[k] - tv[k];
    const double ss = d[0] * d[0] + d[1] * d[1];
    v2d z;
    if (ss <= inside) { /* 81-98 % of the points of the examples */
      z = d * 1.0 + tv[k];
    } else {
      const double norm = sqrt(ss);
      const double f = norm > MARGIN ? MARGIN / norm : 1.0;
      z = d * f + tv[k];
    }
    uv[k] += OVERRELAX * (xv[k] - z);
    xv[k] = rho * (z - uv[k]);
  }
}

#if defined(__x86_64__) || defined(__i386__)
static void project_avx(int n, const double *t, double *u, double *x, double rho, double inside) {
  const int k = kx_smooth_project_avx(n, t, u, x, rho, inside);
  if (k < n)
    kx_smooth_project_scalar(n - k, t + 2 * k, u + 2 * k, x + 2 * k, rho, inside);
}
#endif

/* One level: x (n points) from x0 towards targets t; work holds u, the band and the
 * quotients. */
static int admm(int n, const v2d *t, v2d *x, v2d *work, kx_error *err) {
  v2d *u = work;
  double *ab = (double *)(u + n), *c = ab + 3 * (size_t)n;
  double rho = build_band(n, ab);
  const lapack_int nn = n, kd = 2, ldab = 3;
  lapack_int info = 0;
  LAPACK_dpbtrf("U", &nn, &kd, ab, &ldab, &info);
  if (info != 0)
    return kx_fail(err, KX_E_INTERNAL, "smooth_root_pos: banded factorisation failed (%d)",
                   (int)info);
  memset(u, 0, sizeof(v2d) * (size_t)n);
  band_coeffs(n, ab, c);
  /* below this squared distance the norm is at most MARGIN (sqrt rounds monotonically, and
   * this is under the exact MARGIN²), so the point is inside: no sqrt, no division */
  const double inside = nextafter(MARGIN * MARGIN, 0.0);
  void (*project)(int, const double *, double *, double *, double, double) =
      kx_smooth_project_scalar;
#if defined(__x86_64__) || defined(__i386__)
  if (kx_simd_avx()) /* two points a vector, the same bits (smooth_root_avx.c) */
    project = project_avx;
#endif
  for (int it = 0; it < ADMM_ITERS; it++) {
    project(n, (const double *)t, (double *)u, (double *)x, rho, inside);
    band_solve(n, c, x);
  }
  return 0;
}

int kx_smooth_root(int T, const float *root, float *out, kx_error *err) {
  if (T < KX_SMOOTH_MIN_FRAMES) { /* too short for the smoother: the root as it is */
    memcpy(out, root, sizeof(float) * 3 * (size_t)T);
    return 0;
  }
  /* s: the signal being smoothed, [T][2]; per level: targets, x, band, u, quotients, coarse copy */
  const size_t nT = (size_t)T;
  double *s = malloc(sizeof(double) * 2 * nT);
  /* per point: targets, x, u and the coarse copy (a vector each), the band (3 doubles) and
   * the quotients (K_ROW), in whole vectors */
  v2d *buf = aligned_alloc(sizeof(v2d), sizeof(v2d) * (4 + (3 + K_ROW + 1) / 2) * nT);
  if (!s || !buf) {
    free(s);
    free(buf);
    return kx_fail(err, KX_E_INTERNAL, "smooth_root_pos: out of memory for %d frames", T);
  }
  double mean[2] = {0.0, 0.0};
  for (int t = 0; t < T; t++) {
    mean[0] += root[(size_t)t * 3 + 0];
    mean[1] += root[(size_t)t * 3 + 2];
  }
  for (int t = 0; t < T; t++) {
    s[2 * (size_t)t] = mean[0] / T;
    s[2 * (size_t)t + 1] = mean[1] / T;
  }
  int levels = (int)floor(log2((double)T)) - 4;
  if (levels < 1)
    levels = 1;
  int rc = 0;
  for (int step = 1 << levels;; step /= 2) {
    const int n = (T - 1) / step + 1;
    v2d *tg = buf, *x = tg + nT, *work = x + nT;
    double *c = (double *)(work + nT) + (3 + K_ROW) * nT;
    for (int k = 0; k < n; k++) {
      const size_t f = (size_t)k * step;
      tg[k] = (v2d){root[f * 3 + 0], root[f * 3 + 2]};
      x[k] = (v2d){s[2 * f], s[2 * f + 1]};
    }
    if ((rc = admm(n, tg, x, work, err)) != 0)
      break;
    for (int k = 0; k < n; k++) {
      s[2 * (size_t)k * step] = x[k][0];
      s[2 * (size_t)k * step + 1] = x[k][1];
    }
    /* to the next level: the frames half a stride after each point */
    const int next = step / 2;
    int m = next <= T - 1 ? (T - 1 - next) / step + 1 : 0;
    if (m == n) { /* no point after the last one: extrapolate half a step */
      const size_t last = (size_t)(n - 1) * step, prev = (size_t)(n - 2) * step;
      const size_t dst = (size_t)next + last;
      for (int d = 0; d < 2; d++)
        s[2 * dst + d] = s[2 * last + d] + (s[2 * last + d] - s[2 * prev + d]) / 2;
      m--;
    }
    /* read the points after that write: at stride 1 they are the same frames */
    for (int k = 0; k < n; k++)
      memcpy(c + 2 * (size_t)k, s + 2 * (size_t)k * step, 2 * sizeof(double));
    for (int k = 0; k < m; k++)
      for (int d = 0; d < 2; d++)
        s[2 * ((size_t)next + (size_t)k * step) + d] = (c[2 * k + d] + c[2 * (k + 1) + d]) / 2;
    if (step == 1)
      break;
  }
  if (rc == 0)
    for (int t = 0; t < T; t++) {
      out[(size_t)t * 3 + 0] = (float)s[2 * (size_t)t];
      out[(size_t)t * 3 + 1] = root[(size_t)t * 3 + 1];
      out[(size_t)t * 3 + 2] = (float)s[2 * (size_t)t + 1];
    }
  free(s);
  free(buf);
  return rc;
}
