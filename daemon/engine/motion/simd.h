/* Which vector unit the engine's hot loops use: AVX-512 or AVX where the CPU has it (checked
 * at run time), else their SSE2 or scalar code. Every path gives the same bits; tests force
 * the others to check that. */
#ifndef KX_SIMD_H
#define KX_SIMD_H

typedef enum {
  KX_SIMD_AUTO,   /* the CPU's best */
  KX_SIMD_SSE2,   /* as on an x86-64 CPU without AVX */
  KX_SIMD_SCALAR, /* no vector code at all */
  KX_SIMD_AVX,    /* as on a CPU with AVX but without AVX-512 */
} kx_simd_mode;

/* Tests only: not while other threads run the engine. */
void kx_simd_force(kx_simd_mode mode);
kx_simd_mode kx_simd_forced(void);
/* 1 when the AVX code may run: the CPU has it and nothing forced below it. */
int kx_simd_avx(void);
/* 1 when the AVX-512 code may run: the CPU has AVX-512 F, BW, DQ, VL, CD, VBMI and VBMI2
 * (what the *_avx512.c files are built for) and nothing forced below it. */
int kx_simd_avx512(void);
/* "avx512", "avx", "sse2" or "scalar": what runs now. */
const char *kx_simd_path(void);

#endif
