/* libFuzzer target: the .npz reader (daemon/engine/import/npz_read.h) on any byte string.
 * Oracles on success: every array's byte size is itemsize x prod(shape), its bytes are
 * readable (each is read, so ASan sees a short buffer), its data is aligned for its item
 * size as npz_read.h promises, Fortran order never comes out, names are unique and found by
 * kx_npz_get. On failure: a code and a message. */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "fuzz_check.h"
#include "import/npz_read.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  kx_npz z;
  kx_error err;
  kx_error_clear(&err);
  if (kx_npz_read_mem(data, size, &z, &err) < 0) {
    fuzz_check_error(&err);
    FUZZ_CHECK(z.n == 0 && z.arrays == NULL);
    return 0;
  }
  FUZZ_CHECK(z.n >= 0);
  volatile uint8_t sink = 0;
  for (int i = 0; i < z.n; i++) {
    const kx_npz_array *a = &z.arrays[i];
    FUZZ_CHECK(memchr(a->name, '\0', sizeof a->name) != NULL && a->name[0] != '\0');
    FUZZ_CHECK(memchr(a->descr, '\0', sizeof a->descr) != NULL);
    FUZZ_CHECK(kx_npz_get(&z, a->name) == a);
    FUZZ_CHECK(a->ndim >= 0 && a->ndim <= KX_MAX_DIMS);
    FUZZ_CHECK(!a->fortran_order);
    FUZZ_CHECK(a->itemsize > 0 && a->data != NULL);
    unsigned __int128 nb = a->itemsize;
    for (int d = 0; d < a->ndim; d++) nb *= a->shape[d];
    FUZZ_CHECK(nb == a->nbytes);
    size_t is = a->itemsize;
    if (is <= 16 && (is & (is - 1)) == 0)
      FUZZ_CHECK((uintptr_t)a->data % is == 0);
    const uint8_t *p = a->data;
    for (size_t k = 0; k < a->nbytes; k++) sink ^= p[k];
  }
  (void)sink;
  kx_npz_free(&z);
  FUZZ_CHECK(z.n == 0 && z.arrays == NULL);
  return 0;
}
