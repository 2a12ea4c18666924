/* G1 hinge angles <-> local rotations (g1_hinge.h).
 *
 * The inverse is solved on the stored matrix itself: ψ starts at θ/scale, the local
 * rotation Qk·R(ψ, a_k) is rounded to float32, its angle under the rule computed as the
 * exporter computes it, and ψ corrected by the difference (Newton; the slope is scale) until
 * the angle rounds to θ's float32 or a few steps are done: a float32 matrix on the hinge
 * only reaches angles ~6e-8 apart, so rebuild then projection gives θ to that. Past 90° Kimodo's rule adds
 * ±π·a_f[o] from the atan2 of component o, whose numerator is zero on the hinge: its sign
 * would be float32 noise, so those starts pre-turn by ±1e-5 rad about axis o (far below
 * anything visible) to fix it, and the start whose angle comes back closest wins.
 * A reader whose motion only the tracker will see takes the closed form instead
 * (kx_g1_hinges_near): the rotation on the hinge for θ, to float32 rounding. */
#include "motion/g1_hinge.h"

#include <math.h>
#include <pthread.h>
#include <string.h>

#include "motion/rotation.h"
#include "motion/simd.h"
#include "motion/skeleton.h"

#if defined(__x86_64__) || defined(__i386__)
#include <emmintrin.h>
#define KX_G1_SSE2 1
#endif
#include <sleef.h>

#define BRANCH_TURN 1e-5 /* rad: well above the float32 noise (~1e-7) of a stored entry */
#define NEWTON_STEPS 4

static kx_g1_frames g1_frames;
static pthread_once_t g1_frames_once = PTHREAD_ONCE_INIT;

static void vec_normalise(double v[3]) {
  double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  if (n > 0.0)
    for (int i = 0; i < 3; i++) v[i] /= n;
}

static void g1_frames_init(void) {
  const kx_skeleton *s = kx_skeleton_get(KX_SKEL_G1SKEL34);
  double *K = g1_frames.K;
  for (int r = 0; r < 3; r++)
    for (int c = 0; c < 3; c++) K[r * 3 + c] = s->kimodo_to_mujoco[r][c];
  double Kt[9];
  kx_mat3_transpose(K, Kt);
  for (int i = 0; i < KX_G1_HINGES && i < s->num_hinges; i++) {
    const kx_g1_hinge *g = &s->hinges[i];
    kx_g1_hinge_frame *h = &g1_frames.h[i];
    h->joint = g->kimodo_index;
    double Q[9], KtQ[9], Qk[9];
    kx_quat_to_mat3(g->body_quat_wxyz, Q); /* normalises, as MuJoCo and scipy do */
    kx_mat3_mul_tn(K, Q, KtQ);
    kx_mat3_mul(KtQ, K, Qk);
    kx_mat3_transpose(Qk, h->F);
    /* Kᵀ u: MuJoCo x -> Kimodo z, y -> x, z -> y */
    kx_mat3_vec(Kt, g->axis_mujoco, h->ak);
    vec_normalise(h->ak);
    kx_mat3_vec(h->F, h->ak, h->af);
    vec_normalise(h->af);
    h->axis = 0;
    for (int c = 1; c < 3; c++)
      if (fabs(h->ak[c]) > fabs(h->ak[h->axis]))
        h->axis = c;
    h->pure = fabs(h->ak[h->axis]) == 1.0;
    for (int c = 0; c < 3; c++) h->pure &= c == h->axis || h->ak[c] == 0.0;
    /* R(ψ, e_a) has cos at (b,b), (c,c), sin at (c,b), -sin at (b,c), 1 at (a,a):
     * column a of Fᵀ·R is F's row a, columns b and c turn F's rows b and c */
    const int a = h->axis, b = (a + 1) % 3, c = (a + 2) % 3;
    memset(h->lin, 0, sizeof h->lin);
    for (int i = 0; i < 3; i++) {
      h->lin[0][i * 3 + a] = h->F[a * 3 + i];
      h->lin[1][i * 3 + b] = h->F[b * 3 + i];
      h->lin[2][i * 3 + b] = h->F[c * 3 + i];
      h->lin[1][i * 3 + c] = h->F[c * 3 + i];
      h->lin[2][i * 3 + c] = -h->F[b * 3 + i];
    }
    h->scale = h->ak[0] * h->af[0] + h->ak[1] * h->af[1] + h->ak[2] * h->af[2];
    h->tilted = 0;
    for (int c = 0; c < 3; c++) h->tilted |= c != h->axis && h->af[c] != 0.0;
  }
}

const kx_g1_frames *kx_g1_frames_get(void) {
  pthread_once(&g1_frames_once, g1_frames_init);
  return &g1_frames;
}

static double angle_kimodo(const kx_g1_hinge_frame *h, const double Lp[9]) {
  /* a_f has exact zeros for untilted axes; skip those atan2s (0·finite adds nothing) */
  double a = 0.0;
  if (h->af[0] != 0.0)
    a += atan2(Lp[7], Lp[8]) * h->af[0];
  if (h->af[1] != 0.0)
    a += atan2(Lp[2], Lp[0]) * h->af[1];
  if (h->af[2] != 0.0)
    a += atan2(Lp[3], Lp[4]) * h->af[2];
  return a;
}

static double angle_exact(const kx_g1_hinge_frame *h, const double Lp[9]) {
  double q[4];
  kx_mat3_to_quat(Lp, q); /* w >= 0, so 2·atan2(·, w) lies in [-π, π] */
  double a = 2.0 * atan2(q[1] * h->ak[0] + q[2] * h->ak[1] + q[3] * h->ak[2], q[0]);
  /* -π and π are one rotation: report (-π, π]. Compared in float32, the precision the CSV
   * holds, so an angle within half a float32 step of -π (prints as -3.14159274) goes too. */
  if ((float)a <= (float)-M_PI)
    a += 2.0 * M_PI;
  return a;
}

double kx_g1_hinge_angle(const kx_g1_hinge_frame *h, const double Lp[9], kx_g1_rule rule) {
  return rule == KX_G1_RULE_EXACT ? angle_exact(h, Lp) : angle_kimodo(h, Lp);
}

/* Entry (i, j) of F·L, the same expression kx_mat3_mul evaluates for it (so the same bits). */
static double fl_entry(const double F[9], const float L[9], int i, int j) {
  return F[i * 3 + 0] * (double)L[0 * 3 + j] + F[i * 3 + 1] * (double)L[1 * 3 + j] +
         F[i * 3 + 2] * (double)L[2 * 3 + j];
}

double kx_g1_hinge_angle_of(const kx_g1_hinge_frame *h, const float L[9], kx_g1_rule rule) {
  if (rule == KX_G1_RULE_KIMODO) { /* angle_kimodo, on the entries of L' it reads only */
    double a = 0.0;
    if (h->af[0] != 0.0)
      a += atan2(fl_entry(h->F, L, 2, 1), fl_entry(h->F, L, 2, 2)) * h->af[0];
    if (h->af[1] != 0.0)
      a += atan2(fl_entry(h->F, L, 0, 2), fl_entry(h->F, L, 0, 0)) * h->af[1];
    if (h->af[2] != 0.0)
      a += atan2(fl_entry(h->F, L, 1, 0), fl_entry(h->F, L, 1, 1)) * h->af[2];
    return a;
  }
  double Ld[9], Lp[9];
  kx_mat3_from_f32(L, Ld);
  kx_mat3_mul(h->F, Ld, Lp);
  return kx_g1_hinge_angle(h, Lp, rule);
}

static double wrap_pi(double a) {
  a = remainder(a, 2.0 * M_PI);
  return a <= -M_PI ? a + 2.0 * M_PI : a;
}

/* L = Fᵀ·R(turn, e_o)·R(psi, a_k) in float32; returns its angle under rule. */
static double rotation_at(const kx_g1_hinge_frame *h, double psi, double turn, kx_g1_rule rule,
                          float L[9]) {
  double aa[3], R[9], Lp[9], Ld[9];
  for (int c = 0; c < 3; c++) aa[c] = psi * h->ak[c];
  kx_axis_angle_to_mat3(aa, R);
  if (turn != 0.0) {
    double e[3] = {0, 0, 0}, P[9];
    e[(h->axis + 2) % 3] = turn;
    kx_axis_angle_to_mat3(e, P);
    kx_mat3_mul(P, R, Lp);
  } else {
    memcpy(Lp, R, sizeof R);
  }
  kx_mat3_mul_tn(h->F, Lp, Ld);
  kx_mat3_to_f32(Ld, L);
  return kx_g1_hinge_angle_of(h, L, rule);
}

double kx_g1_hinge_rotation(const kx_g1_hinge_frame *h, double theta, kx_g1_rule rule, float L[9]) {
  const int kimodo = rule == KX_G1_RULE_KIMODO;
  const double gain = kimodo ? h->scale : 1.0;
  /* Kimodo's angle is a weighted sum of atan2s, not an angle mod 2π: only exact wraps */
  if (!kimodo)
    theta = wrap_pi(theta);
  double start[3][2] = {{theta / gain, 0.0}};
  int n = 1;
  if (kimodo && h->tilted && fabs(theta / gain) > M_PI / 2 - 0.1) {
    const double jump = M_PI * h->af[(h->axis + 2) % 3];
    for (int s = -1; s <= 1; s += 2) {
      start[n][0] = (theta - s * jump) / gain;
      start[n++][1] = s * BRANCH_TURN;
    }
  }
  double best = INFINITY, best_w = 0.0;
  for (int k = 0; k < n; k++) {
    double psi = start[k][0];
    for (int it = 0; it < NEWTON_STEPS; it++) {
      psi = fmax(-M_PI, fmin(M_PI, psi)); /* one turn: beyond it the hinge comes round */
      float cand[9];
      const double w = rotation_at(h, psi, start[k][1], rule, cand);
      const double d = kimodo ? theta - w : wrap_pi(theta - w);
      if (fabs(d) < best) {
        best = fabs(d);
        best_w = w;
        memcpy(L, cand, sizeof cand);
      }
      /* done once the float32 the exporter prints is the one asked for */
      if ((float)w == (float)theta || fabs(d) < 1e-12)
        return best_w;
      psi += d / gain;
    }
  }
  return best_w;
}

/* ψ for θ, or NAN where the closed form is not the rotation the rule maps to θ */
static double closed_psi(const kx_g1_hinge_frame *h, double theta, kx_g1_rule rule) {
  const int kimodo = rule == KX_G1_RULE_KIMODO;
  const double psi = kimodo ? theta / h->scale : wrap_pi(theta);
  if (!h->pure || (kimodo && (fabs(psi) > M_PI || (h->tilted && fabs(psi) > M_PI / 2 - 0.1))))
    return NAN;
  return psi;
}

/* L = Fᵀ·R(ψ, a_k) with sn, cs = sin, cos of ψ·a_k[axis] (a_k = ±e_axis): nine lanes of
 * lin[0] + cs·lin[1] + sn·lin[2] */
static inline void closed_rotation(const kx_g1_hinge_frame *h, double sn, double cs, float L[9]) {
  for (int k = 0; k < 9; k++) L[k] = (float)(h->lin[0][k] + cs * h->lin[1][k] + sn * h->lin[2][k]);
}

/* sn[i], cs[i] of x[i], i < n: SLEEF's deterministic sincos (3.5 ULP, far below a float32
 * step; the same bits on SSE2 and in portable C) */
static void sincos_n(const double *x, double *sn, double *cs, int n) {
  int i = 0;
#ifdef KX_G1_SSE2
  if (kx_simd_forced() != KX_SIMD_SCALAR)
    for (; i + 2 <= n; i += 2) {
      const Sleef___m128d_2 r = Sleef_cinz_sincosd2_u35sse2(_mm_loadu_pd(x + i));
      _mm_storeu_pd(sn + i, r.x);
      _mm_storeu_pd(cs + i, r.y);
    }
#endif
  for (; i < n; i++) {
    const Sleef_double_2 r = Sleef_cinz_sincosd1_u35purec(x[i]);
    sn[i] = r.x;
    cs[i] = r.y;
  }
}

double kx_g1_hinge_rotation_near(const kx_g1_hinge_frame *h, double theta, kx_g1_rule rule,
                                 float L[9]) {
  const double psi = closed_psi(h, theta, rule);
  if (isnan(psi))
    return kx_g1_hinge_rotation(h, theta, rule, L);
  double x = psi * h->ak[h->axis], sn, cs;
  sincos_n(&x, &sn, &cs, 1);
  closed_rotation(h, sn, cs, L);
  return rule == KX_G1_RULE_KIMODO ? theta : psi;
}

void kx_g1_hinges_near(const kx_g1_frames *g1, const double theta[KX_G1_HINGES], kx_g1_rule rule,
                       float *L, double ang[KX_G1_HINGES]) {
  enum { N = KX_G1_HINGES + 1 }; /* an even count: sincos two at a time throughout */
  double x[N], sn[N], cs[N];
  unsigned solve = 0; /* the hinges the closed form does not give */
  for (int i = 0; i < KX_G1_HINGES; i++) {
    const kx_g1_hinge_frame *h = &g1->h[i];
    const double psi = closed_psi(h, theta[i], rule);
    if (isnan(psi))
      solve |= 1u << i;
    x[i] = isnan(psi) ? 0.0 : psi * h->ak[h->axis];
    ang[i] = rule == KX_G1_RULE_KIMODO ? theta[i] : psi;
  }
  x[KX_G1_HINGES] = 0.0;
  sincos_n(x, sn, cs, N);
  for (int i = 0; i < KX_G1_HINGES; i++) {
    const kx_g1_hinge_frame *h = &g1->h[i];
    float *Lj = L + (size_t)h->joint * 9;
    if (solve & (1u << i))
      ang[i] = kx_g1_hinge_rotation(h, theta[i], rule, Lj);
    else
      closed_rotation(h, sn[i], cs[i], Lj);
  }
}

void kx_g1_hinge_angles_near(const kx_g1_frames *g1, const double theta[KX_G1_HINGES],
                             kx_g1_rule rule, double ang[KX_G1_HINGES]) {
  for (int i = 0; i < KX_G1_HINGES; i++) {
    const kx_g1_hinge_frame *h = &g1->h[i];
    const double psi = closed_psi(h, theta[i], rule);
    float L[9]; /* the solve's rotation, not kept */
    ang[i] = isnan(psi)                  ? kx_g1_hinge_rotation(h, theta[i], rule, L)
             : rule == KX_G1_RULE_KIMODO ? theta[i]
                                         : psi;
  }
}

void kx_g1_hinge_rotation_kimodo_reader(const kx_g1_hinge_frame *h, double theta, float L[9]) {
  double aa[3], R[9], Lj[9];
  for (int c = 0; c < 3; c++) aa[c] = theta * h->af[c];
  kx_axis_angle_to_mat3(aa, R);
  kx_mat3_mul_tn(h->F, R, Lj);
  kx_mat3_to_f32(Lj, L);
}
