/* Sinks: where exporters' bytes go. The file sink batches small writes (npy headers, zip
 * records) and passes large ones (array data) straight to write(2). */
#include <errno.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "sink.h"

#define KX_FILE_SINK_BUF (1u << 20)

static int file_fail(kx_file_sink *fs, int e, kx_error *err) {
  char buf[128];
  /* GNU strerror_r: thread-safe, returns the message (maybe not in buf) */
  const char *msg = strerror_r(e, buf, sizeof buf);
  if (e == ENOSPC)
    return kx_fail(err, KX_E_IO_ERROR, "write %s: %s (disk full)", fs->name, msg);
  return kx_fail(err, KX_E_IO_ERROR, "write %s: %s", fs->name, msg);
}

/* write(2) until everything is out: regular files may return short counts on signals or
 * quota limits, and a retry then reports the real error (ENOSPC, EDQUOT). */
static int write_all(kx_file_sink *fs, const uint8_t *p, size_t len, kx_error *err) {
  while (len > 0) {
    ssize_t n = write(fs->fd, p, len);
    if (n < 0) {
      if (errno == EINTR)
        continue;
      return file_fail(fs, errno, err);
    }
    if (n == 0) /* no progress and no error: avoid spinning forever */
      return file_fail(fs, EIO, err);
    p += n;
    len -= (size_t)n;
  }
  return 0;
}

int kx_file_sink_flush(kx_file_sink *fs, kx_error *err) {
  if (fs->len == 0)
    return 0;
  size_t n = fs->len;
  fs->len = 0; /* dropped even on error: the file is unusable either way */
  return write_all(fs, fs->buf, n, err);
}

static int file_write(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  kx_file_sink *fs = (kx_file_sink *)s;
  if (len <= fs->cap - fs->len) {
    if (len > 0)
      memcpy(fs->buf + fs->len, buf, len);
    fs->len += len;
  } else {
    if (kx_file_sink_flush(fs, err) < 0)
      return -1;
    if (len >= fs->cap) {
      if (write_all(fs, buf, len, err) < 0)
        return -1;
    } else {
      memcpy(fs->buf, buf, len);
      fs->len = len;
    }
  }
  s->bytes += len;
  return 0;
}

int kx_file_sink_init(kx_file_sink *fs, int fd, const char *name, kx_error *err) {
  memset(fs, 0, sizeof *fs);
  fs->base.write = file_write;
  fs->fd = fd;
  size_t n = strlen(name);
  if (n >= sizeof fs->name)
    n = sizeof fs->name - 1;
  memcpy(fs->name, name, n);
  fs->name[n] = '\0';
  fs->buf = malloc(KX_FILE_SINK_BUF);
  if (fs->buf == NULL)
    return kx_fail(err, KX_E_INTERNAL, "%s: out of memory for the write buffer", fs->name);
  fs->cap = KX_FILE_SINK_BUF;
  return 0;
}

void kx_file_sink_release(kx_file_sink *fs) {
  free(fs->buf);
  fs->buf = NULL;
  fs->len = fs->cap = 0;
}

static int mem_write(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  kx_mem_sink *ms = (kx_mem_sink *)s;
  if (len > ms->cap - ms->len) {
    if (len > SIZE_MAX / 2 - ms->len)
      return kx_fail(err, KX_E_INTERNAL, "memory sink: size overflow");
    size_t cap = ms->cap ? ms->cap : 4096;
    while (cap - ms->len < len)
      cap *= 2;
    uint8_t *p = realloc(ms->data, cap);
    if (p == NULL)
      return kx_fail(err, KX_E_INTERNAL, "memory sink: out of memory (%zu bytes)", cap);
    ms->data = p;
    ms->cap = cap;
  }
  if (len > 0)
    memcpy(ms->data + ms->len, buf, len);
  ms->len += len;
  s->bytes += len;
  return 0;
}

void kx_mem_sink_init(kx_mem_sink *ms) {
  memset(ms, 0, sizeof *ms);
  ms->base.write = mem_write;
}

void kx_mem_sink_release(kx_mem_sink *ms) {
  free(ms->data);
  ms->data = NULL;
  ms->len = ms->cap = 0;
}
