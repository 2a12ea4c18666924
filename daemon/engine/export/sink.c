/* Sinks: where exporters' bytes go. The file sink batches small writes (npy headers, zip
 * records, text) in a 64 KiB buffer and hands large ones (array data, text blocks) to the
 * kernel from the caller's memory, in one writev(2) together with whatever is buffered:
 * array bytes are never copied in user space. Arrays given by reference (write_ref: the
 * NPZ's) wait for the flush, so a whole stored NPZ is one system call: each write(2) into
 * a file also pays the file's time stamps and the journal, once per call. Text formatted in
 * place (reserve/commit: the BVH's) is written into the buffer itself, grown to what is
 * asked, and goes out as the buffer does. */
#include <errno.h>
#include <stdlib.h>
#include <string.h>
#include <sys/uio.h>
#include <unistd.h>

#include "export/sink.h"

#define KX_FILE_SINK_BUF (64u << 10)
/* From this size a write goes straight to the kernel (after what is buffered). */
#define KX_FILE_SINK_DIRECT (16u << 10)

static int file_fail(kx_file_sink *fs, int e, kx_error *err) {
  char buf[128];
  /* GNU strerror_r: thread-safe, returns the message (maybe not in buf) */
  const char *msg = strerror_r(e, buf, sizeof buf);
  if (e == ENOSPC)
    return kx_fail(err, KX_E_IO_ERROR, "write %s: %s (disk full)", fs->name, msg);
  return kx_fail(err, KX_E_IO_ERROR, "write %s: %s", fs->name, msg);
}

/* writev(2) until everything is out: regular files may return short counts on signals or
 * quota limits, and a retry then reports the real error (ENOSPC, EDQUOT). */
static int write_all(kx_file_sink *fs, struct iovec *iov, int n, kx_error *err) {
  while (n > 0 && iov[0].iov_len == 0) {
    iov++;
    n--;
  }
  while (n > 0) {
    ssize_t w = writev(fs->fd, iov, n);
    if (w < 0) {
      if (errno == EINTR)
        continue;
      return file_fail(fs, errno, err);
    }
    if (w == 0) /* no progress and no error: avoid spinning forever */
      return file_fail(fs, EIO, err);
    size_t left = (size_t)w;
    while (n > 0 && left >= iov[0].iov_len) {
      left -= iov[0].iov_len;
      iov++;
      n--;
    }
    if (n > 0) {
      iov[0].iov_base = (uint8_t *)iov[0].iov_base + left;
      iov[0].iov_len -= left;
    }
  }
  return 0;
}

/* The buffer's bytes since the last piece become a piece of their own. */
static void queue_tail(kx_file_sink *fs) {
  if (fs->len > fs->queued) {
    fs->iov[fs->n_iov++] =
        (struct iovec){.iov_base = fs->buf + fs->queued, .iov_len = fs->len - fs->queued};
    fs->queued = fs->len;
  }
}

/* Everything pending, plus buf (NULL: nothing more), in one writev. */
static int write_pending(kx_file_sink *fs, const void *buf, size_t len, kx_error *err) {
  queue_tail(fs);
  if (buf)
    fs->iov[fs->n_iov++] = (struct iovec){.iov_base = (void *)buf, .iov_len = len};
  int n = fs->n_iov;
  fs->n_iov = 0; /* dropped even on error: the file is unusable either way */
  fs->len = fs->queued = 0;
  return n ? write_all(fs, fs->iov, n, err) : 0;
}

int kx_file_sink_flush(kx_file_sink *fs, kx_error *err) { return write_pending(fs, NULL, 0, err); }

static int file_write(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  kx_file_sink *fs = (kx_file_sink *)s;
  if (len < KX_FILE_SINK_DIRECT) {
    if (len > fs->cap - fs->len && write_pending(fs, NULL, 0, err) < 0)
      return -1;
    if (len > 0)
      memcpy(fs->buf + fs->len, buf, len);
    fs->len += len;
  } else if (write_pending(fs, buf, len, err) < 0) {
    return -1;
  }
  s->bytes += len;
  return 0;
}

/* Large stable bytes join the pending pieces (the buffer stays append-only until the next
 * writev, so its pieces stay valid too); small ones are copied as write does. */
static int file_write_ref(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  kx_file_sink *fs = (kx_file_sink *)s;
  if (len < KX_FILE_SINK_DIRECT)
    return file_write(s, buf, len, err);
  if (fs->n_iov + 2 >= KX_FILE_SINK_IOV) {
    if (write_pending(fs, buf, len, err) < 0)
      return -1;
  } else {
    queue_tail(fs);
    fs->iov[fs->n_iov++] = (struct iovec){.iov_base = (void *)buf, .iov_len = len};
  }
  s->bytes += len;
  return 0;
}

/* The buffer's end, after the buffer is written out when it is short (and grown when n is
 * more than it holds: nothing in it is pending then). */
static void *file_reserve(kx_sink *s, size_t n, kx_error *err) {
  kx_file_sink *fs = (kx_file_sink *)s;
  if (n <= fs->cap - fs->len)
    return fs->buf + fs->len;
  if (write_pending(fs, NULL, 0, err) < 0)
    return NULL;
  if (n > fs->cap) {
    uint8_t *b = malloc(n);
    if (b == NULL) {
      kx_fail(err, KX_E_INTERNAL, "%s: out of memory for a %zu-byte write buffer", fs->name, n);
      return NULL;
    }
    free(fs->buf);
    fs->buf = b;
    fs->cap = n;
  }
  return fs->buf;
}

static int file_commit(kx_sink *s, size_t used, kx_error *err) {
  kx_file_sink *fs = (kx_file_sink *)s;
  if (used > fs->cap - fs->len)
    return kx_fail(err, KX_E_INTERNAL, "write %s: %zu bytes committed beyond the room", fs->name,
                   used);
  fs->len += used;
  s->bytes += used;
  return 0;
}

int kx_file_sink_init(kx_file_sink *fs, int fd, const char *name, kx_error *err) {
  memset(fs, 0, sizeof *fs);
  fs->base.write = file_write;
  fs->base.write_ref = file_write_ref;
  fs->base.reserve = file_reserve;
  fs->base.commit = file_commit;
  fs->fd = fd;
  size_t n = strlen(name);
  if (n >= sizeof fs->name)
    n = sizeof fs->name - 1;
  memcpy(fs->name, name, n);
  fs->name[n] = '\0';
  fs->buf = malloc(KX_FILE_SINK_BUF);
  fs->iov = malloc(KX_FILE_SINK_IOV * sizeof *fs->iov);
  if (fs->buf == NULL || fs->iov == NULL) {
    kx_file_sink_release(fs);
    return kx_fail(err, KX_E_INTERNAL, "%s: out of memory for the write buffer", fs->name);
  }
  fs->cap = KX_FILE_SINK_BUF;
  return 0;
}

void kx_file_sink_release(kx_file_sink *fs) {
  free(fs->buf);
  free(fs->iov);
  fs->buf = NULL;
  fs->iov = NULL;
  fs->len = fs->cap = fs->queued = 0;
  fs->n_iov = 0;
}

/* Room for len more bytes. */
static int mem_grow(kx_mem_sink *ms, size_t len, kx_error *err) {
  if (len > ms->cap - ms->len) {
    if (len > SIZE_MAX / 2 - ms->len)
      return kx_fail(err, KX_E_INTERNAL, "memory sink: size overflow");
    size_t cap = ms->cap ? ms->cap : 4096;
    while (cap - ms->len < len) cap *= 2;
    uint8_t *p = realloc(ms->data, cap);
    if (p == NULL)
      return kx_fail(err, KX_E_INTERNAL, "memory sink: out of memory (%zu bytes)", cap);
    ms->data = p;
    ms->cap = cap;
  }
  return 0;
}

static int mem_write(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  kx_mem_sink *ms = (kx_mem_sink *)s;
  if (mem_grow(ms, len, err) < 0)
    return -1;
  if (len > 0)
    memcpy(ms->data + ms->len, buf, len);
  ms->len += len;
  s->bytes += len;
  return 0;
}

static void *mem_reserve(kx_sink *s, size_t n, kx_error *err) {
  kx_mem_sink *ms = (kx_mem_sink *)s;
  return mem_grow(ms, n ? n : 1, err) < 0 ? NULL : ms->data + ms->len; /* never NULL for 0 */
}

static int mem_commit(kx_sink *s, size_t used, kx_error *err) {
  kx_mem_sink *ms = (kx_mem_sink *)s;
  if (used > ms->cap - ms->len)
    return kx_fail(err, KX_E_INTERNAL, "memory sink: %zu bytes committed beyond the room", used);
  ms->len += used;
  s->bytes += used;
  return 0;
}

void kx_mem_sink_init(kx_mem_sink *ms) {
  memset(ms, 0, sizeof *ms);
  ms->base.write = mem_write;
  ms->base.reserve = mem_reserve;
  ms->base.commit = mem_commit;
}

void kx_mem_sink_release(kx_mem_sink *ms) {
  free(ms->data);
  ms->data = NULL;
  ms->len = ms->cap = 0;
}
