/* See simd.h. The CPU's answer is read once: kx_simd_avx512() runs on every BVH line, and
 * its seven __builtin_cpu_supports were a tenth of a microsecond each time. */
#include "motion/simd.h"

static kx_simd_mode forced;

void kx_simd_force(kx_simd_mode mode) { forced = mode; }
kx_simd_mode kx_simd_forced(void) { return forced; }

#if defined(__x86_64__) || defined(__i386__)
enum { CPU_AVX = 1, CPU_AVX512 = 2, CPU_KNOWN = 4 };

/* CPU_* bits; threads racing on the first call store the same value */
static int cpu_bits(void) {
  static int bits;
  int v = __atomic_load_n(&bits, __ATOMIC_RELAXED);
  if (v & CPU_KNOWN)
    return v;
  __builtin_cpu_init();
  v = CPU_KNOWN;
  if (__builtin_cpu_supports("avx"))
    v |= CPU_AVX;
  if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw") &&
      __builtin_cpu_supports("avx512dq") && __builtin_cpu_supports("avx512vl") &&
      __builtin_cpu_supports("avx512cd") && __builtin_cpu_supports("avx512vbmi") &&
      __builtin_cpu_supports("avx512vbmi2"))
    v |= CPU_AVX512;
  __atomic_store_n(&bits, v, __ATOMIC_RELAXED);
  return v;
}
#endif

int kx_simd_avx(void) {
#if defined(__x86_64__) || defined(__i386__)
  return (forced == KX_SIMD_AUTO || forced == KX_SIMD_AVX) && (cpu_bits() & CPU_AVX);
#else
  return 0;
#endif
}

int kx_simd_avx512(void) {
#if defined(__x86_64__) || defined(__i386__)
  return forced == KX_SIMD_AUTO && (cpu_bits() & CPU_AVX512);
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
