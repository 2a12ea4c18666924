/* smooth_root_pos as Kimodo's kimodo/motion_rep/smooth_root.py computes it: y unchanged, the
 * ground-plane (x, z) path smoothed as one 2-D signal by a multigrid ADMM smoother that keeps
 * each frame within 0.06 m of the root (no position weight, over-relaxation 1.8, 500
 * iterations per level, penalty ‖A x‖² with A the second difference). The system matrix
 * AᵀA + ρI is symmetric positive definite with two bands, so LAPACK's banded Cholesky
 * (dpbtrf) is factored once per level and every iteration solves exactly in O(n), by
 * band_solve: dpbtrs's two substitutions, written out for kd = 2.
 *
 * Kimodo's level loop interpolates once more after the finest level (stride 1 to "stride 0"),
 * which replaces each frame by the mean of it and the next, the last extrapolated first; that
 * is part of its definition and kept here. */
#include <lapacke.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "motion/derive.h"

#define MARGIN 0.06
#define OVERRELAX 1.8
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

/* Solves UᵀU x = b for the two columns of x (n each) on dpbtrf's factor (kd = 2): what
 * LAPACK's dpbtrs does, in the reference BLAS dtbsv's order of operations (so the same bits,
 * the diagonal divided, not multiplied by its inverse). At n <= a few hundred the library
 * call costs ~8x this in its own overhead (LAPACKE's NaN scans of the band and the right-hand
 * sides, dtbsv's per-column set-up), 2,000 times per clip. */
static void band_solve(int n, const double *ab, double *x) {
  double *bx = x, *bz = x + n;  /* the two columns side by side: independent chains */
  for (int j = 0; j < n; j++) { /* Uᵀ y = b, forward; row 0 of the band is U(j-2, j) */
    const double *u = ab + (size_t)j * 3;
    double tx = bx[j], tz = bz[j];
    if (j >= 2)
      tx = tx - u[0] * bx[j - 2], tz = tz - u[0] * bz[j - 2];
    if (j >= 1)
      tx = tx - u[1] * bx[j - 1], tz = tz - u[1] * bz[j - 1];
    bx[j] = tx / u[2], bz[j] = tz / u[2];
  }
  for (int j = n - 1; j >= 0; j--) { /* U x = y, backward; dtbsv skips a zero */
    const double *u = ab + (size_t)j * 3;
    for (int r = 0; r < 2; r++) {
      double *b = r ? bz : bx;
      if (b[j] == 0.0)
        continue;
      const double t = b[j] = b[j] / u[2];
      if (j >= 1)
        b[j - 1] = b[j - 1] - t * u[1];
      if (j >= 2)
        b[j - 2] = b[j - 2] - t * u[0];
    }
  }
}

/* One level: x (n points, x coords then z coords) from x0 towards targets t. */
static int admm(int n, const double *t, double *x, double *work, kx_error *err) {
  double *ab = work, *u = ab + 3 * (size_t)n;
  double rho = build_band(n, ab);
  lapack_int info = LAPACKE_dpbtrf(LAPACK_COL_MAJOR, 'U', n, 2, ab, 3);
  if (info != 0)
    return kx_fail(err, KX_E_INTERNAL, "smooth_root_pos: banded factorisation failed (%d)",
                   (int)info);
  memset(u, 0, sizeof(double) * 2 * (size_t)n);
  for (int it = 0; it < ADMM_ITERS; it++) {
    for (int k = 0; k < n; k++) { /* z: x + u projected into the margin disc around t */
      double dx = x[k] + u[k] - t[k], dz = x[n + k] + u[n + k] - t[n + k];
      double norm = sqrt(dx * dx + dz * dz);
      const double f = norm > MARGIN ? MARGIN / norm : 1.0; /* × 1 is exact: no branch */
      const double zx = dx * f + t[k], zz = dz * f + t[n + k];
      u[k] += OVERRELAX * (x[k] - zx);
      u[n + k] += OVERRELAX * (x[n + k] - zz);
      x[k] = rho * (zx - u[k]);
      x[n + k] = rho * (zz - u[n + k]);
    }
    band_solve(n, ab, x);
  }
  return 0;
}

int kx_smooth_root(int T, const float *root, float *out, kx_error *err) {
  if (T < KX_SMOOTH_MIN_FRAMES) { /* too short for the smoother: the root as it is */
    memcpy(out, root, sizeof(float) * 3 * (size_t)T);
    return 0;
  }
  /* s: the signal being smoothed, [T][2]; per level: targets, x, band, z, u, coarse copy */
  const size_t nT = (size_t)T;
  double *s = malloc(sizeof(double) * 2 * nT);
  double *buf = malloc(sizeof(double) * 14 * nT);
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
    double *tg = buf, *x = tg + 2 * nT, *work = x + 2 * nT, *c = work + 8 * nT;
    for (int k = 0; k < n; k++) {
      const size_t f = (size_t)k * step;
      tg[k] = root[f * 3 + 0];
      tg[n + k] = root[f * 3 + 2];
      x[k] = s[2 * f];
      x[n + k] = s[2 * f + 1];
    }
    if ((rc = admm(n, tg, x, work, err)) != 0)
      break;
    for (int k = 0; k < n; k++) {
      s[2 * (size_t)k * step] = x[k];
      s[2 * (size_t)k * step + 1] = x[n + k];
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
