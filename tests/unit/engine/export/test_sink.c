/* Sinks: file sink buffering, direct writes and writes by reference land every byte in
 * order; short writes and
 * EINTR are retried; errors are io_error naming the file; the memory sink grows; room
 * reserved and committed (written in place) lands in order with the rest, and a sink
 * without reserve gets it through a bounce buffer. */
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/time.h>
#include <unistd.h>

#include <cmocka.h>

#include "export/sink.h"
#include "testutil.h"

static void fill(uint8_t *p, size_t n, uint32_t seed) {
  for (size_t i = 0; i < n; i++) {
    seed = seed * 1103515245u + 12345u;
    p[i] = (uint8_t)(seed >> 16);
  }
}

/* n malloc'd bytes of fill's pattern. */
static uint8_t *filled(size_t n, uint32_t seed) {
  uint8_t *p = malloc(n);
  assert_non_null(p);
  fill(p, n, seed);
  return p;
}

/* The file at path holds exactly src[0, n); it is removed. */
static void file_holds(const char *path, const uint8_t *src, size_t n) {
  size_t len;
  uint8_t *got = kx_test_slurp(path, &len);
  assert_int_equal(len, n);
  assert_memory_equal(got, src, n);
  free(got);
  unlink(path);
}

/* Small writes (buffered), large ones (direct, with what is buffered in the same writev)
 * and writes that straddle a full buffer must come out in order. */
static void test_file_sink_mixed_writes(void **state) {
  (void)state;
  char path[] = "/tmp/kx-test-sink-XXXXXX";
  int fd = mkstemp(path);
  assert_true(fd >= 0);
  size_t total = 5u << 20;
  uint8_t *src = filled(total, 7);

  kx_file_sink fs;
  kx_error err;
  assert_int_equal(kx_file_sink_init(&fs, fd, path, &err), 0);
  assert_true(fs.cap >= (16u << 10));
  size_t sizes[] = {1,     30,    128,  4096,  3u << 20, 17,    (1u << 20) - 5, 100, 999999, 0,
                    16383, 16384, 5000, 60000, 65536,    65535, 70000,          1,   64};
  size_t off = 0;
  for (size_t i = 0; i < sizeof sizes / sizeof sizes[0] && off < total; i++) {
    size_t n = sizes[i] < total - off ? sizes[i] : total - off;
    assert_int_equal(kx_sink_write(&fs.base, src + off, n, &err), 0);
    off += n;
    assert_int_equal(fs.base.bytes, off);
  }
  assert_int_equal(kx_file_sink_flush(&fs, &err), 0);
  kx_file_sink_release(&fs);
  close(fd);

  file_holds(path, src, off);
  free(src);
}

/* Stable bytes by reference (write_ref) among copied ones: everything in order, small
 * references copied, more references than one writev holds, a buffer that fills between
 * them; nothing reaches the file before the flush while the pieces fit. */
static void test_file_sink_refs_in_order(void **state) {
  (void)state;
  char path[] = "/tmp/kx-test-sink-XXXXXX";
  int fd = mkstemp(path);
  assert_true(fd >= 0);
  size_t total = 12u << 20;
  uint8_t *src = filled(total, 11);

  kx_file_sink fs;
  kx_error err;
  assert_int_equal(kx_file_sink_init(&fs, fd, path, &err), 0);
  size_t off = 0;
  struct stat st;
  for (int i = 0; i < 3; i++) { /* header, array, header, array, ...: as an NPZ */
    assert_int_equal(kx_sink_write(&fs.base, src + off, 90, &err), 0);
    off += 90;
    assert_int_equal(kx_sink_write_ref(&fs.base, src + off, 200000, &err), 0);
    off += 200000;
  }
  assert_int_equal(fstat(fd, &st), 0);
  assert_int_equal(st.st_size, 0); /* all still pending */
  for (int i = 0; i < 150; i++) {  /* more pieces than KX_FILE_SINK_IOV */
    size_t small = (size_t)(i % 7) * 3000, big = 16384 + (size_t)i * 97;
    assert_int_equal(kx_sink_write(&fs.base, src + off, small, &err), 0);
    off += small;
    assert_int_equal(kx_sink_write_ref(&fs.base, src + off, i % 5 ? big : 100, &err), 0);
    off += i % 5 ? big : 100;
    assert_int_equal(fs.base.bytes, off);
  }
  assert_int_equal(kx_sink_write(&fs.base, src + off, 3u << 20, &err), 0); /* direct */
  off += 3u << 20;
  assert_int_equal(kx_sink_write(&fs.base, src + off, 33, &err), 0);
  off += 33;
  assert_int_equal(kx_file_sink_flush(&fs, &err), 0);
  kx_file_sink_release(&fs);
  close(fd);

  file_holds(path, src, off);
  free(src);
}

static void test_file_sink_bad_fd_names_file(void **state) {
  (void)state;
  kx_file_sink fs;
  kx_error err;
  kx_error_clear(&err);
  assert_int_equal(kx_file_sink_init(&fs, -1, "runs/walk.npz.tmp", &err), 0);
  uint8_t big[1u << 16];
  memset(big, 1, sizeof big);
  /* buffered: the error shows at flush */
  assert_int_equal(kx_sink_write(&fs.base, big, 10, &err), 0);
  assert_int_equal(kx_file_sink_flush(&fs, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "runs/walk.npz.tmp"));
  assert_non_null(strstr(err.message, strerror(EBADF)));
  kx_file_sink_release(&fs);
}

/* /dev/full fails every write with ENOSPC: the message must say so plainly. */
static void test_file_sink_enospc_reads_clearly(void **state) {
  (void)state;
  int fd = open("/dev/full", O_WRONLY);
  if (fd < 0)
    kx_test_skip("/dev/full cannot be opened here");
  kx_file_sink fs;
  kx_error err;
  assert_int_equal(kx_file_sink_init(&fs, fd, "out/motion.npz", &err), 0);
  size_t n = 2u << 20; /* larger than the buffer: written directly */
  uint8_t *buf = calloc(1, n);
  assert_non_null(buf);
  assert_int_equal(kx_sink_write(&fs.base, buf, n, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "out/motion.npz"));
  assert_non_null(strstr(err.message, "No space left on device"));
  kx_file_sink_release(&fs);
  free(buf);
  close(fd);
}

/* A pipe read slowly while a timer signal without SA_RESTART interrupts the writer: write(2)
 * returns short counts and EINTR, and the sink must still deliver every byte in order. */
typedef struct drain {
  int fd;
  uint8_t *got;
  size_t len, cap;
} drain;

static void *drain_main(void *arg) {
  drain *d = arg;
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGALRM);
  pthread_sigmask(SIG_BLOCK, &set, NULL); /* the signals go to the writer */
  for (;;) {
    ssize_t n = read(d->fd, d->got + d->len, d->cap - d->len < 4096 ? d->cap - d->len : 4096);
    if (n < 0 && errno == EINTR)
      continue;
    if (n <= 0)
      break;
    d->len += (size_t)n;
    if ((d->len / 4096) % 16 == 0)
      usleep(50);
  }
  return NULL;
}

static volatile sig_atomic_t alarms;
static void on_alarm(int sig) {
  (void)sig;
  alarms++;
}

static void test_file_sink_short_writes_and_eintr(void **state) {
  (void)state;
  int p[2];
  assert_int_equal(pipe(p), 0);
  size_t total = 6u << 20;
  uint8_t *src = filled(total, 99);
  drain d = {.fd = p[0], .got = malloc(total + 1), .len = 0, .cap = total + 1};
  assert_non_null(d.got);

  struct sigaction sa, old;
  memset(&sa, 0, sizeof sa);
  sa.sa_handler = on_alarm; /* no SA_RESTART: blocked writes return early */
  sigemptyset(&sa.sa_mask);
  assert_int_equal(sigaction(SIGALRM, &sa, &old), 0);
  pthread_t th;
  assert_int_equal(pthread_create(&th, NULL, drain_main, &d), 0);
  struct itimerval it = {{0, 500}, {0, 500}};
  setitimer(ITIMER_REAL, &it, NULL);

  kx_file_sink fs;
  kx_error err;
  assert_int_equal(kx_file_sink_init(&fs, p[1], "pipe", &err), 0);
  assert_int_equal(kx_sink_write(&fs.base, src, 3u << 20, &err), 0); /* direct */
  size_t off = 3u << 20;
  for (int i = 0; off < total; i++) { /* buffered, and direct after buffered bytes (writev) */
    size_t want = i % 5 == 4 ? 100000 : 1000;
    size_t n = total - off < want ? total - off : want;
    assert_int_equal(kx_sink_write(&fs.base, src + off, n, &err), 0);
    off += n;
  }
  assert_int_equal(kx_file_sink_flush(&fs, &err), 0);
  struct itimerval stop = {{0, 0}, {0, 0}};
  setitimer(ITIMER_REAL, &stop, NULL);
  kx_file_sink_release(&fs);
  close(p[1]);
  pthread_join(th, NULL);
  sigaction(SIGALRM, &old, NULL);
  close(p[0]);

  assert_int_equal(d.len, total);
  assert_memory_equal(d.got, src, total);
  free(d.got);
  free(src);
}

static void test_mem_sink_grows(void **state) {
  (void)state;
  kx_mem_sink ms;
  kx_error err;
  kx_mem_sink_init(&ms);
  uint8_t chunk[777];
  size_t total = 0;
  for (int i = 0; i < 3000; i++) {
    fill(chunk, sizeof chunk, (uint32_t)i);
    size_t n = (size_t)(i % 7) * 111;
    assert_int_equal(kx_sink_write(&ms.base, chunk, n, &err), 0);
    total += n;
  }
  assert_int_equal(ms.len, total);
  assert_int_equal(ms.base.bytes, total);
  assert_true(ms.cap >= ms.len);
  /* content check */
  size_t off = 0;
  for (int i = 0; i < 3000; i++) {
    fill(chunk, sizeof chunk, (uint32_t)i);
    size_t n = (size_t)(i % 7) * 111;
    assert_memory_equal(ms.data + off, chunk, n);
    off += n;
  }
  kx_mem_sink_release(&ms);
  assert_null(ms.data);
}

/* Room written in place among plain writes and references: the buffer flushed when short,
 * grown past its size for a large room, a room left uncommitted appending nothing. */
static void test_file_sink_reserve_commit(void **state) {
  (void)state;
  char path[] = "/tmp/kx-test-sink-XXXXXX";
  int fd = mkstemp(path);
  assert_true(fd >= 0);
  size_t total = 8u << 20;
  uint8_t *src = filled(total, 23);

  kx_file_sink fs;
  kx_error err;
  assert_int_equal(kx_file_sink_init(&fs, fd, path, &err), 0);
  const size_t cap0 = fs.cap;
  size_t off = 0;
  /* room sizes: small, the whole buffer, more than it (grows), then small again */
  size_t rooms[] = {100, 5000, cap0, cap0 + 1, 3 * cap0, 17, 70000, 1u << 20, 64, 0, 999};
  for (size_t i = 0; i < sizeof rooms / sizeof rooms[0]; i++) {
    assert_int_equal(kx_sink_write(&fs.base, src + off, 33, &err), 0);
    off += 33;
    assert_int_equal(kx_sink_write_ref(&fs.base, src + off, 20000, &err), 0); /* pending */
    off += 20000;
    uint8_t *p = fs.base.reserve(&fs.base, rooms[i], &err);
    assert_non_null(p);
    assert_true(fs.cap >= rooms[i]);
    memset(p, 0xab, rooms[i]); /* the whole room is ours */
    const size_t used = rooms[i] - rooms[i] / 3;
    memcpy(p, src + off, used);
    assert_int_equal(fs.base.commit(&fs.base, used, &err), 0);
    off += used;
    assert_int_equal(fs.base.bytes, off);
    assert_non_null(fs.base.reserve(&fs.base, 500, &err)); /* not committed: nothing */
  }
  assert_true(fs.cap >= 3 * cap0);
  assert_int_equal(kx_file_sink_flush(&fs, &err), 0);
  kx_file_sink_release(&fs);
  close(fd);

  file_holds(path, src, off);
  free(src);
}

/* A full disk shows at the reserve that must flush, and at the flush after a commit: io_error
 * naming the file; a commit beyond the room is refused. */
static void test_file_sink_reserve_enospc(void **state) {
  (void)state;
  int fd = open("/dev/full", O_WRONLY);
  if (fd < 0)
    kx_test_skip("/dev/full cannot be opened here");
  kx_file_sink fs;
  kx_error err;
  assert_int_equal(kx_file_sink_init(&fs, fd, "out/walk.bvh", &err), 0);
  char *p = fs.base.reserve(&fs.base, 1000, &err);
  assert_non_null(p);
  memset(p, 'x', 1000);
  assert_int_equal(fs.base.commit(&fs.base, 1000, &err), 0); /* buffered */
  kx_error_clear(&err);
  assert_null(fs.base.reserve(&fs.base, 2 * fs.cap, &err)); /* must write the 1000 first */
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "out/walk.bvh"));
  assert_non_null(strstr(err.message, "No space left on device"));

  p = fs.base.reserve(&fs.base, 4096, &err);
  assert_non_null(p);
  memset(p, 'y', 4096);
  kx_error_clear(&err);
  assert_int_equal(fs.base.commit(&fs.base, fs.cap + 1, &err), -1);
  assert_int_equal(err.code, KX_E_INTERNAL);
  assert_non_null(strstr(err.message, "out/walk.bvh"));
  assert_int_equal(fs.base.commit(&fs.base, 4096, &err), 0);
  kx_error_clear(&err);
  assert_int_equal(kx_file_sink_flush(&fs, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "out/walk.bvh"));
  assert_non_null(strstr(err.message, "No space left on device"));
  kx_file_sink_release(&fs);
  close(fd);
}

/* The memory sink's room is its own end, grown as asked; commits and writes interleave. */
static void test_mem_sink_reserve_commit(void **state) {
  (void)state;
  kx_mem_sink ms;
  kx_error err;
  kx_mem_sink_init(&ms);
  assert_non_null(ms.base.reserve(&ms.base, 0, &err)); /* even 0 bytes on an empty sink */
  size_t total = 3u << 20, off = 0;
  uint8_t *src = filled(total, 5);
  for (int i = 0; off + 300000 < total; i++) {
    const size_t n = (size_t)(i % 9) * 33333 + 1, used = n - (size_t)i % 2;
    uint8_t *p = ms.base.reserve(&ms.base, n, &err);
    assert_non_null(p);
    assert_ptr_equal(p, ms.data + ms.len);
    assert_true(ms.cap - ms.len >= n);
    memcpy(p, src + off, used);
    assert_int_equal(ms.base.commit(&ms.base, used, &err), 0);
    off += used;
    assert_int_equal(kx_sink_write(&ms.base, src + off, 77, &err), 0);
    off += 77;
    assert_int_equal(ms.len, off);
    assert_int_equal(ms.base.bytes, off);
  }
  assert_non_null(ms.base.reserve(&ms.base, 10, &err)); /* not committed: nothing */
  assert_int_equal(ms.len, off);
  assert_memory_equal(ms.data, src, off);
  kx_error_clear(&err);
  assert_int_equal(ms.base.commit(&ms.base, ms.cap - ms.len + 1, &err), -1);
  assert_int_equal(err.code, KX_E_INTERNAL);
  kx_error_clear(&err);
  assert_null(ms.base.reserve(&ms.base, SIZE_MAX / 2, &err)); /* beyond any memory */
  assert_int_equal(err.code, KX_E_INTERNAL);
  assert_int_equal(ms.len, off);
  kx_mem_sink_release(&ms);
  free(src);
}

/* A sink with write only: kx_sink_room writes the room's bytes from the caller's bounce
 * buffer, refuses a room larger than it, and passes a write error on. */
typedef struct write_only_sink {
  kx_sink base;
  uint8_t got[4096];
  size_t len, allow;
} write_only_sink;

static int write_only(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  write_only_sink *w = (write_only_sink *)s;
  if (len > w->allow || len > sizeof w->got - w->len)
    return kx_fail(err, KX_E_IO_ERROR, "write held.bvh: disk full");
  memcpy(w->got + w->len, buf, len);
  w->len += len, w->allow -= len, s->bytes += len;
  return 0;
}

static void test_sink_room_bounce(void **state) {
  (void)state;
  write_only_sink w = {.base = {.write = write_only}, .allow = 900};
  char bounce[256];
  kx_sink_room room;
  kx_error err;
  kx_sink_room_init(&room, &w.base, bounce, sizeof bounce);
  for (int i = 0; i < 3; i++) {
    char *p = kx_sink_room_get(&room, 200, &err);
    assert_ptr_equal(p, bounce);
    memset(p, 'a' + i, 200);
    assert_int_equal(kx_sink_room_commit(&room, 150, &err), 0);
  }
  assert_int_equal(w.len, 450);
  for (int i = 0; i < 3; i++)
    for (int k = 0; k < 150; k++) assert_int_equal(w.got[150 * i + k], 'a' + i);
  kx_error_clear(&err);
  assert_null(kx_sink_room_get(&room, sizeof bounce + 1, &err));
  assert_int_equal(err.code, KX_E_INTERNAL);
  assert_non_null(kx_sink_room_get(&room, 256, &err));
  kx_error_clear(&err);
  assert_int_equal(kx_sink_room_commit(&room, 256, &err), 0);
  assert_int_equal(kx_sink_room_commit(&room, 256, &err), -1); /* 194 bytes left */
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "held.bvh"));

  kx_mem_sink ms; /* with reserve: no bounce, the sink's own bytes */
  kx_mem_sink_init(&ms);
  kx_sink_room_init(&room, &ms.base, bounce, sizeof bounce);
  char *p = kx_sink_room_get(&room, 100000, &err);
  assert_non_null(p);
  assert_ptr_equal(p, ms.data);
  memset(p, 'z', 100000);
  assert_int_equal(kx_sink_room_commit(&room, 99999, &err), 0);
  assert_int_equal(ms.len, 99999);
  kx_mem_sink_release(&ms);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_file_sink_mixed_writes),
      cmocka_unit_test(test_file_sink_refs_in_order),
      cmocka_unit_test(test_file_sink_bad_fd_names_file),
      cmocka_unit_test(test_file_sink_enospc_reads_clearly),
      cmocka_unit_test(test_file_sink_short_writes_and_eintr),
      cmocka_unit_test(test_mem_sink_grows),
      cmocka_unit_test(test_file_sink_reserve_commit),
      cmocka_unit_test(test_file_sink_reserve_enospc),
      cmocka_unit_test(test_mem_sink_reserve_commit),
      cmocka_unit_test(test_sink_room_bounce),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
