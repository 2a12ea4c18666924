/* Hierarchy helpers on float32 [T,J,3,3] arrays (double internally); see motion.h.
 *   G[j] = G[parent] L[j], root G = L; L[j] = G[parent]ᵀ G[j].
 *   FK: p[j] = p[parent] + G[parent] (n[j] - n[parent]), root at root_positions. */
#include <stdlib.h>
#include <string.h>

#include "motion/m3.h"
#include "motion/motion.h"
#include "motion/simd.h"

#if defined(__x86_64__) || defined(__i386__)
void kx_global_from_local_avx(const kx_skeleton *s, int T, const float *local, float *global);
void kx_motion_fk_avx(const kx_skeleton *s, int T, const float *global, const float *root,
                      const double (*off)[3], float *posed);
#endif

void kx_motion_global_from_local(const kx_skeleton *s, int T, const float *local, float *global) {
  const int J = s->num_joints;
  double g[KX_MOTION_MAX_JOINTS][9];
  if (J > KX_MOTION_MAX_JOINTS)
    abort(); /* tables are generated; cannot happen */
#if defined(__x86_64__) || defined(__i386__)
  if (kx_simd_avx()) { /* the same bits (kinematics_avx.c) */
    kx_global_from_local_avx(s, T, local, global);
    return;
  }
#endif
  for (int t = 0; t < T; t++) {
    const float *l = local + (size_t)t * J * 9;
    float *o = global + (size_t)t * J * 9;
    for (int j = 0; j < J; j++) {
      double lj[9];
      m3_from_f32(l + (size_t)j * 9, lj);
      int p = s->parents[j];
      if (p < 0)
        memcpy(g[j], lj, sizeof lj);
      else
        m3_mul(g[p], lj, g[j]);
      m3_to_f32(g[j], o + (size_t)j * 9);
    }
  }
}

void kx_motion_local_from_global(const kx_skeleton *s, int T, const float *global, float *local) {
  const int J = s->num_joints;
  for (int t = 0; t < T; t++) {
    const float *g = global + (size_t)t * J * 9;
    float *o = local + (size_t)t * J * 9;
    for (int j = 0; j < J; j++) m3_local_of(s->parents, g, j, o + (size_t)j * 9);
  }
}

void kx_motion_fk(const kx_skeleton *s, int T, const float *global, const float *root,
                  float *posed) {
  const int J = s->num_joints;
  double p[KX_MOTION_MAX_JOINTS][3], off[KX_MOTION_MAX_JOINTS][3];
  if (J > KX_MOTION_MAX_JOINTS)
    abort();
  for (int j = 0; j < J; j++) /* bone offsets n[j] - n[parent], the same every frame */
    for (int c = 0; c < 3; c++)
      off[j][c] = s->parents[j] < 0 ? 0.0
                                    : s->neutral_joints[j][c] - s->neutral_joints[s->parents[j]][c];
#if defined(__x86_64__) || defined(__i386__)
  if (kx_simd_avx()) { /* the same bits (kinematics_avx.c) */
    kx_motion_fk_avx(s, T, global, root, (const double(*)[3])off, posed);
    return;
  }
#endif
  for (int t = 0; t < T; t++) {
    const float *g = global + (size_t)t * J * 9;
    float *o = posed + (size_t)t * J * 3;
    for (int j = 0; j < J; j++) {
      int par = s->parents[j];
      if (par < 0) {
        for (int c = 0; c < 3; c++)
          p[j][c] = root ? (double)root[(size_t)t * 3 + c] : s->neutral_joints[j][c];
      } else {
        const float *gp = g + (size_t)par * 9; /* kx_mat3_vec's sums, on the float32 G */
        for (int c = 0; c < 3; c++)
          p[j][c] =
              p[par][c] + ((double)gp[c * 3 + 0] * off[j][0] + (double)gp[c * 3 + 1] * off[j][1] +
                           (double)gp[c * 3 + 2] * off[j][2]);
      }
      for (int c = 0; c < 3; c++) o[(size_t)j * 3 + c] = (float)p[j][c];
    }
  }
}
