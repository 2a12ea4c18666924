/* Shared by every libFuzzer target: a check that aborts (so libFuzzer and the replay driver
 * report it), and the check of a returned error. Needs only kxcommon. */
#ifndef KX_FUZZ_CHECK_H
#define KX_FUZZ_CHECK_H

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "common/kx_error.h"

#define FUZZ_CHECK(cond)                                                            \
  do {                                                                              \
    if (!(cond)) {                                                                  \
      fprintf(stderr, "%s:%d: fuzz check failed: %s\n", __FILE__, __LINE__, #cond); \
      abort();                                                                      \
    }                                                                               \
  } while (0)

/* An error as the daemon could send it: a real code, a NUL-terminated message. */
static inline void fuzz_check_error(const kx_error *err) {
  FUZZ_CHECK(err->code > KX_OK && err->code < KX_CODE_COUNT);
  FUZZ_CHECK(memchr(err->message, '\0', sizeof err->message) != NULL);
  FUZZ_CHECK(err->message[0] != '\0');
  FUZZ_CHECK(kx_code_from_name(kx_code_name(err->code)) == err->code);
}

#endif
