/* Where an exporter's bytes go: a buffered file descriptor or a growable memory buffer.
 * Exporters know nothing else about the destination. */
#ifndef KX_SINK_H
#define KX_SINK_H

#include <stddef.h>
#include <stdint.h>
#include <sys/uio.h>

#include "common/kx_error.h"

typedef struct kx_sink kx_sink;
struct kx_sink {
  /* Returns 0 or -1 with *err set (io_error naming the path). */
  int (*write)(kx_sink *s, const void *buf, size_t len, kx_error *err);
  /* As write, for bytes that stay valid and unchanged until the sink's owner flushes or
   * releases it (a motion's arrays): the sink may keep the pointer instead of the bytes.
   * NULL: write. */
  int (*write_ref)(kx_sink *s, const void *buf, size_t len, kx_error *err);
  uint64_t bytes; /* written so far */
};

static inline int kx_sink_write(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  return s->write(s, buf, len, err);
}

static inline int kx_sink_write_ref(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  return s->write_ref ? s->write_ref(s, buf, len, err) : s->write(s, buf, len, err);
}

/* Buffered writer over an open fd; `name` (copied) appears in error messages. Bytes
 * given by reference (write_ref) wait, with the buffer's, for one writev(2). */
#define KX_FILE_SINK_IOV 64
typedef struct kx_file_sink {
  kx_sink base;
  int fd;
  char name[512];
  uint8_t *buf;
  size_t len, cap;
  size_t queued;     /* buf[0, queued) is already in iov */
  int n_iov;         /* pending pieces, in file order */
  struct iovec *iov; /* [KX_FILE_SINK_IOV] */
} kx_file_sink;

int kx_file_sink_init(kx_file_sink *fs, int fd, const char *name, kx_error *err);
int kx_file_sink_flush(kx_file_sink *fs, kx_error *err);
void kx_file_sink_release(kx_file_sink *fs); /* frees the buffer; does not close fd */

typedef struct kx_mem_sink {
  kx_sink base;
  uint8_t *data;
  size_t len, cap;
} kx_mem_sink;

void kx_mem_sink_init(kx_mem_sink *ms);
void kx_mem_sink_release(kx_mem_sink *ms);

#endif
