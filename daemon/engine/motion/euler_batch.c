/* kx_mat3_to_euler_zyx_deg over many matrices, its atan2 calls batched for kx_atan2v:
 * the same rules (rotation.c), in three steps: every argument pair first (z's uses cos x and
 * sin x from the matrix entries, not from x), one kx_atan2v over all of them, then degrees.
 * Only where m[7] and m[8] are both zero does z need x itself; those few follow singly. */
#include <math.h>
#include <string.h>

#include "motion/atan2v.h"
#include "motion/rotation.h"

#define KX_DEG (180.0 / M_PI)
#define EULER_CHUNK 64 /* matrices per kx_atan2v call: 3 x 64 pairs on the stack */

static void chunk(const double *m, int n, double *zyx) {
  /* pairs in the order y, x, z per matrix */
  double ya[3 * EULER_CHUNK + 3], xa[3 * EULER_CHUNK + 3], ang[3 * EULER_CHUNK + 3];
  unsigned char gimbal[EULER_CHUNK], late[EULER_CHUNK];
  for (int i = 0; i < n; i++) {
    const double *r = m + 9 * i;
    double cy = sqrt(r[0] * r[0] + r[3] * r[3]);
    double cx = 1.0, sx = 0.0;
    ya[3 * i] = -r[6], xa[3 * i] = cy;
    gimbal[i] = !(cy > 1e-12);
    late[i] = 0;
    ya[3 * i + 1] = gimbal[i] ? 0.0 : r[7], xa[3 * i + 1] = gimbal[i] ? 1.0 : r[8];
    if (!gimbal[i]) {
      double h = sqrt(r[7] * r[7] + r[8] * r[8]);
      if (h > 0.0)
        cx = r[8] / h, sx = r[7] / h;
      else
        late[i] = 1; /* cos x, sin x of atan2(m7, m8) itself, below */
    }
    ya[3 * i + 2] = -(r[1] * cx - r[2] * sx), xa[3 * i + 2] = r[4] * cx - r[5] * sx;
  }
  int pairs = 3 * n;
  for (; pairs % 4; pairs++) /* whole vectors: no tail on the slower scalar path */
    ya[pairs] = 0.0, xa[pairs] = 1.0;
  kx_atan2v(ya, xa, ang, (size_t)pairs);
  for (int i = 0; i < n; i++) {
    const double *r = m + 9 * i;
    double x = gimbal[i] ? 0.0 : ang[3 * i + 1], z = ang[3 * i + 2];
    if (late[i]) {
      double cx = cos(x), sx = sin(x), zy = -(r[1] * cx - r[2] * sx), zx = r[4] * cx - r[5] * sx;
      kx_atan2v(&zy, &zx, &z, 1);
    }
    zyx[3 * i] = z * KX_DEG;
    zyx[3 * i + 1] = ang[3 * i] * KX_DEG;
    zyx[3 * i + 2] = x * KX_DEG;
  }
}

void kx_mat3_to_euler_zyx_deg_n(const double *m, int n, double *zyx) {
  for (int k = 0; k < n; k += EULER_CHUNK)
    chunk(m + 9 * k, n - k < EULER_CHUNK ? n - k : EULER_CHUNK, zyx + 3 * k);
}
