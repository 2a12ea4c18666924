/* Where convert's jobs allocate. A file's arrays (~5 MB for a 150-frame clip) are
 * malloc'd and freed per file; glibc keeps the freed blocks (the thresholds cli.c sets),
 * so each job faults its working set in once. But glibc gives every thread its own
 * arena, in 4 KiB pages: on the VMs measured a first touch of a 4 KiB page costs
 * ~11 us, ~1,250 faults (~13 ms of CPU) a job, and a second job pays them again.
 * So: one arena for all jobs (they allocate ~40 blocks a file: its lock is not
 * contended), grown once by M_TOP_PAD and advised MADV_HUGEPAGE, where a 2 MiB
 * page is one fault. With THP off ("never") the advice does nothing. */
#include "convert_heap.h"

#include <malloc.h>
#include <stdint.h>
#include <stdlib.h>
#include <sys/mman.h>
#include <unistd.h>

#define HUGE_PAGE ((uintptr_t)2 << 20)
#define HEAP_PAD (64 << 20) /* the jobs' working sets, far above a few files' */

static void *filler; /* the heap below the first huge page: held, never touched */

int kx_convert_heap_start(void) {
  if (mallopt(M_ARENA_MAX, 1) != 1 || mallopt(M_TOP_PAD, HEAP_PAD) != 1)
    return 0;
  /* The next block comes from the top of the brk heap (which ends at the break): one
   * larger than the top and ending just below the next 2 MiB boundary grows the heap by
   * the pad, and the blocks after it start at that boundary. The header malloc writes
   * after it stays below the boundary: a 4 KiB page touched in a 2 MiB range before the
   * advice would keep that range in 4 KiB pages. */
  const uintptr_t brk0 = (uintptr_t)sbrk(0);
  uintptr_t lo = (brk0 + HUGE_PAGE - 1) & ~(HUGE_PAGE - 1);
  if (lo - brk0 < ((uintptr_t)1 << 20)) /* the top holds ~132 KiB at start */
    lo += HUGE_PAGE;
  filler = malloc(lo - brk0 - 64);
  const uintptr_t hi = (uintptr_t)sbrk(0) & ~(HUGE_PAGE - 1);
  if (filler == NULL || hi <= lo) { /* no brk heap to grow (a sanitizer's malloc, a limit) */
    mallopt(M_TOP_PAD, 128 << 10);  /* glibc's default: later growths as before */
    return 0;
  }
  return madvise((void *)lo, hi - lo, MADV_HUGEPAGE) == 0;
}

void kx_convert_heap_end(void) {
  free(filler);
  filler = NULL;
}
