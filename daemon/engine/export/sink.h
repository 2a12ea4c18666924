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
  /* Room for n bytes at the sink's end, for the caller to write its bytes in place (text
   * formatted straight into the destination, no second copy), then commit(used <= n)
   * appends the first `used` of them. Nothing else is called on the sink in between; a
   * reserve without its commit appends nothing. NULL with *err set on failure (the file
   * sink may flush first: io_error naming the path). Both NULL: kx_sink_room below. */
  void *(*reserve)(kx_sink *s, size_t n, kx_error *err);
  int (*commit)(kx_sink *s, size_t used, kx_error *err);
  uint64_t bytes; /* written so far */
};

static inline int kx_sink_write(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  return s->write(s, buf, len, err);
}

static inline int kx_sink_write_ref(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  return s->write_ref ? s->write_ref(s, buf, len, err) : s->write(s, buf, len, err);
}

/* A caller's room to write into: the sink's own (reserve) where it has it, else a bounce
 * buffer of the caller's that kx_sink_room_commit writes. */
typedef struct kx_sink_room {
  kx_sink *sink;
  char *bounce; /* NULL: the sink reserves */
  size_t bounce_cap;
} kx_sink_room;

/* `bounce` (bounce_cap bytes, the caller's) is used only when the sink has no reserve. */
static inline void kx_sink_room_init(kx_sink_room *r, kx_sink *s, char *bounce, size_t bounce_cap) {
  *r = (kx_sink_room){.sink = s, .bounce = s->reserve ? NULL : bounce, .bounce_cap = bounce_cap};
}

/* n bytes to write into (n <= bounce_cap without reserve), or NULL with *err set. */
static inline char *kx_sink_room_get(kx_sink_room *r, size_t n, kx_error *err) {
  if (r->bounce == NULL)
    return r->sink->reserve(r->sink, n, err);
  if (n > r->bounce_cap) {
    kx_fail(err, KX_E_INTERNAL, "sink: %zu bytes asked of a %zu-byte buffer", n, r->bounce_cap);
    return NULL;
  }
  return r->bounce;
}

/* The first `used` bytes of the last kx_sink_room_get's room go to the sink. */
static inline int kx_sink_room_commit(kx_sink_room *r, size_t used, kx_error *err) {
  if (r->bounce == NULL)
    return r->sink->commit(r->sink, used, err);
  return used ? r->sink->write(r->sink, r->bounce, used, err) : 0;
}

/* Buffered writer over an open fd; `name` (copied) appears in error messages. Bytes
 * given by reference (write_ref) wait, with the buffer's, for one writev(2). reserve hands
 * out the buffer itself, flushing it first when it is short and growing it (kept until
 * release) for more than it holds. */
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

/* A growable buffer; reserve grows it and hands out its end. */
typedef struct kx_mem_sink {
  kx_sink base;
  uint8_t *data;
  size_t len, cap;
} kx_mem_sink;

void kx_mem_sink_init(kx_mem_sink *ms);
void kx_mem_sink_release(kx_mem_sink *ms);

#endif
