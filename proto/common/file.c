/* Operator files: see file.h. */
#include "common/file.h"

#include <errno.h>
#include <fcntl.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

int kx_file_open_regular(const char *path, const char *what, kx_error *err) {
  int fd = open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0)
    return kx_fail(err, KX_E_IO_ERROR, "%s %s: %s", what, path, strerror(errno));
  struct stat st;
  if (fstat(fd, &st) < 0) {
    int e = errno;
    close(fd);
    return kx_fail(err, KX_E_IO_ERROR, "%s %s: %s", what, path, strerror(e));
  }
  if (!S_ISREG(st.st_mode)) {
    close(fd);
    return kx_fail(err, KX_E_IO_ERROR, "%s %s: not a regular file", what, path);
  }
  return fd;
}

ssize_t kx_file_read_upto(int fd, char *buf, size_t cap, int stop_at_newline) {
  size_t n = 0;
  while (n < cap) {
    ssize_t r = read(fd, buf + n, cap - n);
    if (r < 0 && errno == EINTR)
      continue;
    if (r < 0)
      return -1;
    if (r == 0 || (stop_at_newline && memchr(buf + n, '\n', (size_t)r) != NULL))
      return (ssize_t)(n + (size_t)r);
    n += (size_t)r;
  }
  return (ssize_t)n;
}
