/* Two helpers of the store tests on a kx_test_root (fsutil.h): a path below the root, and
 * a staged file with the given content. */
#ifndef KX_TEST_STORETEST_H
#define KX_TEST_STORETEST_H

#include <stdio.h>
#include <string.h>
#include <unistd.h>

#include "fsutil.h"
#include "store/stage.h"

static inline void kx_test_path(char *out, size_t cap, const kx_test_root *r, const char *rel) {
  snprintf(out, cap, "%s/%s", r->path, rel);
}

/* Stages rel with the given content; returns 0 or -1 with err. */
static inline int stage_write(kx_stage *st, const char *rel, const char *content, kx_error *err) {
  int fd = kx_stage_open(st, rel, err);
  if (fd < 0)
    return -1;
  size_t n = strlen(content);
  assert_int_equal(write(fd, content, n), (ssize_t)n);
  assert_int_equal(close(fd), 0);
  return 0;
}

#endif
