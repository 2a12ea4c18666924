/* The frame rates a motion may have, for every layer: the daemon's request options, the
 * engine's builder and resampling, the CLI. Below 0.001, 1/fps (a BVH's Frame Time) or
 * T/fps (an AMASS length) overflows or rounds to nonsense; nothing real is that slow (a
 * frame every 1000 s). */
#ifndef KX_COMMON_RATES_H
#define KX_COMMON_RATES_H

#define KX_FPS_MIN 0.001
#define KX_FPS_MAX 1000.0

#endif
