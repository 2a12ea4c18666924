/* Sines and cosines of many angles in degrees: SLEEF's deterministic 1.0-ULP sincos, which
 * gives the same bits on every path (AVX, SSE2, scalar) and machine; not always glibc's last
 * bit. */
#ifndef KX_SINCOSV_H
#define KX_SINCOSV_H

#include <stddef.h>

/* sn[i], cs[i] = sin, cos of deg[i] · (π / 180), the radians as deg * (M_PI / 180.0) rounds. */
void kx_sincosv_deg(const double *deg, double *sn, double *cs, size_t n);

#endif
