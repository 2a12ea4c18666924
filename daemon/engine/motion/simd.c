/* See simd.h. */
#include "motion/simd.h"

static kx_simd_mode forced;

void kx_simd_force(kx_simd_mode mode) { forced = mode; }
kx_simd_mode kx_simd_forced(void) { return forced; }

int kx_simd_avx(void) {
#if defined(__x86_64__) || defined(__i386__)
  return (forced == KX_SIMD_AUTO || forced == KX_SIMD_AVX) && __builtin_cpu_supports("avx");
#else
  return 0;
#endif
}

int kx_simd_avx512(void) {
#if defined(__x86_64__) || defined(__i386__)
  return forced == KX_SIMD_AUTO && __builtin_cpu_supports("avx512f") &&
         __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512dq") &&
         __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512cd") &&
         __builtin_cpu_supports("avx512vbmi") && __builtin_cpu_supports("avx512vbmi2");
#else
  return 0;
#endif
}

const char *kx_simd_path(void) {
  if (kx_simd_avx512())
    return "avx512";
  if (kx_simd_avx())
    return "avx";
#if defined(__x86_64__) || defined(__i386__)
  if (forced != KX_SIMD_SCALAR)
    return "sse2";
#endif
  return "scalar";
}
