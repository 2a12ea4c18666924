/* kx_bvh_kimodo_locals_block's AVX build (bvh_lanes.h with -mavx); called only where the
 * CPU has AVX (bvh_kimodo.c). */
#include "export/bvh_lanes.h"

void kx_bvh_kimodo_block_avx(const kx_bvh_kimodo *k, int t0, int n, void *work, float *lp);

void kx_bvh_kimodo_block_avx(const kx_bvh_kimodo *k, int t0, int n, void *work, float *lp) {
  kx_bvh_lanes_block(k, t0, n, work, lp);
}
