/* kxclient.c: the bytes it sends, how it reads replies (pipelined, closed connection,
 * timeout) and its connect errors (the export header: test_export_header.c). The "daemon" here is a
 * plain Unix socket in the test, so these run without kimodo-exportd. */
#include <errno.h>
#include <netinet/in.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmocka.h>

#include <cjson/cJSON.h>

#include "kxclient.h"
#include "kxp.h"

/* ---- a fake daemon on a Unix socket ------------------------------------ */

typedef struct fake {
  char dir[64];
  char path[96];
  int lfd;
} fake;

static int fake_setup(void **state) {
  fake *f = calloc(1, sizeof *f);
  if (f == NULL)
    return -1;
  snprintf(f->dir, sizeof f->dir, "/tmp/kxclient-test-XXXXXX");
  if (mkdtemp(f->dir) == NULL)
    return -1;
  snprintf(f->path, sizeof f->path, "%s/sock", f->dir);
  struct sockaddr_un sa = {.sun_family = AF_UNIX};
  snprintf(sa.sun_path, sizeof sa.sun_path, "%s", f->path);
  f->lfd = socket(AF_UNIX, SOCK_STREAM, 0);
  if (f->lfd < 0 || bind(f->lfd, (struct sockaddr *)&sa, sizeof sa) < 0 || listen(f->lfd, 4) < 0)
    return -1;
  *state = f;
  return 0;
}

static int fake_teardown(void **state) {
  fake *f = *state;
  close(f->lfd);
  unlink(f->path);
  rmdir(f->dir);
  free(f);
  return 0;
}

/* Reads one whole frame from fd with the proto decoder. */
static void read_frame(int fd, kx_frame *out) {
  kx_decoder d;
  kx_decoder_init(&d, 1 << 20, 1 << 24);
  uint8_t buf[4096];
  for (;;) {
    ssize_t n = read(fd, buf, 1000); /* odd splits on purpose */
    assert_true(n > 0);
    size_t off = 0;
    while (off < (size_t)n) {
      size_t used;
      kx_error err;
      int rc = kx_decoder_feed(&d, buf + off, (size_t)n - off, &used, &err);
      assert_true(rc >= 0);
      off += used;
      if (rc == 1) {
        kx_decoder_take(&d, out);
        return;
      }
    }
  }
}

static void write_reply(int fd, const char *json) {
  uint8_t *buf;
  size_t len;
  assert_int_equal(kx_reply_frame(json, strlen(json), &buf, &len), 0);
  assert_true(write(fd, buf, len) == (ssize_t)len);
  free(buf);
}

/* A client connected to the fake daemon; returns the daemon's end. */
static int connect_fake(fake *f, int timeout_ms, kx_client **c) {
  kx_error err;
  assert_int_equal(kx_client_connect_unix(f->path, timeout_ms, c, &err), 0);
  int sfd = accept(f->lfd, NULL, NULL);
  assert_true(sfd >= 0);
  return sfd;
}

static void test_send_export_bytes_and_pipelined_replies(void **state) {
  fake *f = *state;
  kx_client *c;
  kx_error err;
  int sfd = connect_fake(f, 5000, &c);
  assert_int_equal(kx_client_set_token(c, "tok", &err), 0);

  enum { T = 10, J = 30 };
  static float pj[T * J * 3], rm[T * J * 9];
  static uint8_t fc[T * 4];
  for (size_t i = 0; i < sizeof pj / sizeof *pj; i++) pj[i] = (float)i * 0.5f;
  for (size_t i = 0; i < sizeof rm / sizeof *rm; i++)
    rm[i] = (float)(i % 9 == 0 || i % 9 == 4 || i % 9 == 8);
  for (size_t i = 0; i < sizeof fc; i++) fc[i] = (uint8_t)(i & 1);
  kx_client_array arr[3] = {
      {.name = "posed_joints", .dtype = "<f4", .ndim = 3, .shape = {T, J, 3}, .data = pj},
      {.name = "global_rot_mats", .dtype = "<f4", .ndim = 4, .shape = {T, J, 3, 3}, .data = rm},
      {.name = "foot_contacts", .dtype = "|b1", .ndim = 2, .shape = {T, 4}, .data = fc},
  };
  kx_export_opts o = {.skeleton = "somaskel30", .output = "a", .n_formats = -1, .id = "one"};
  /* Two requests before any reply: pipelining. */
  assert_int_equal(kx_client_send_export(c, arr, 3, &o, &err), 0);
  kx_frame fr;
  read_frame(sfd, &fr);
  assert_true(fr.payload_len == sizeof pj + sizeof rm + sizeof fc);
  assert_memory_equal(fr.payload, pj, sizeof pj);
  assert_memory_equal(fr.payload + sizeof pj, rm, sizeof rm);
  assert_memory_equal(fr.payload + sizeof pj + sizeof rm, fc, sizeof fc);
  cJSON *h = cJSON_Parse(fr.header);
  assert_string_equal(cJSON_GetObjectItemCaseSensitive(h, "token")->valuestring, "tok");
  assert_string_equal(cJSON_GetObjectItemCaseSensitive(h, "id")->valuestring, "one");
  cJSON_Delete(h);
  kx_frame_free(&fr);

  assert_int_equal(kx_client_send_op(c, "ping", "two", &err), 0);
  read_frame(sfd, &fr);
  assert_true(fr.payload_len == 0);
  h = cJSON_Parse(fr.header);
  assert_string_equal(cJSON_GetObjectItemCaseSensitive(h, "op")->valuestring, "ping");
  assert_string_equal(cJSON_GetObjectItemCaseSensitive(h, "token")->valuestring, "tok");
  cJSON_Delete(h);
  kx_frame_free(&fr);

  /* Both replies in one write: the client must keep the second one's bytes. */
  const char *r1 = "{\"id\":\"one\",\"ok\":true,\"paths\":[\"a.npz\",\"a.bvh\"],\"samples\":1,"
                   "\"frames\":10,\"elapsed_ms\":1.5}";
  const char *r2 = "{\"id\":\"two\",\"ok\":false,\"error\":{\"code\":\"bad_shape\","
                   "\"message\":\"posed_joints: expected [T,30,3]\"}}";
  uint8_t *b1, *b2;
  size_t l1, l2;
  assert_int_equal(kx_reply_frame(r1, strlen(r1), &b1, &l1), 0);
  assert_int_equal(kx_reply_frame(r2, strlen(r2), &b2, &l2), 0);
  uint8_t *both = malloc(l1 + l2);
  memcpy(both, b1, l1);
  memcpy(both + l1, b2, l2);
  assert_true(write(sfd, both, l1 + l2) == (ssize_t)(l1 + l2));
  free(both);
  free(b1);
  free(b2);

  kx_reply r;
  assert_int_equal(kx_client_recv_reply(c, &r, &err), 0);
  assert_true(r.ok);
  assert_string_equal(r.id, "one");
  assert_int_equal(r.n_paths, 2);
  assert_string_equal(r.paths[0], "a.npz");
  assert_string_equal(r.paths[1], "a.bvh");
  assert_int_equal(r.samples, 1);
  assert_int_equal(r.frames, 10);
  assert_true(r.elapsed_ms == 1.5);
  assert_int_equal(r.code, KX_OK);
  assert_int_equal(kx_reply_error(&r, &err), 0);
  /* The reply's own text, and its members through the accessors. */
  assert_int_equal(r.json_len, strlen(r1));
  assert_string_equal(r.json, r1);
  assert_string_equal(kx_reply_string(&r, "id"), "one");
  assert_null(kx_reply_string(&r, "frames"));
  assert_null(kx_reply_string(&r, "nope"));
  double v = 0;
  assert_int_equal(kx_reply_number(&r, "frames", &v), 0);
  assert_true(v == 10);
  assert_int_equal(kx_reply_number(&r, "id", &v), -1);
  assert_int_equal(kx_reply_number(&r, "nope", &v), -1);
  kx_reply_free(&r);
  /* A freed (zeroed) reply has no members. */
  assert_null(kx_reply_string(&r, "id"));
  assert_int_equal(kx_reply_number(&r, "frames", &v), -1);

  assert_int_equal(kx_client_recv_reply(c, &r, &err), 0);
  assert_false(r.ok);
  assert_string_equal(r.id, "two");
  assert_int_equal(r.code, KX_E_BAD_SHAPE);
  assert_string_equal(r.code_name, "bad_shape");
  assert_string_equal(r.message, "posed_joints: expected [T,30,3]");
  assert_int_equal(r.n_paths, 0);
  assert_int_equal(kx_reply_error(&r, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_SHAPE);
  kx_reply_free(&r);

  /* The daemon closes: a clear io_error, not a hang or a crash. */
  close(sfd);
  assert_int_equal(kx_client_recv_reply(c, &r, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "closed"));
  kx_client_close(c);
}

/* send_raw: the caller's header text goes out byte for byte, the client's token put first
 * only when the header has none; a header that is not a JSON object is refused unsent. */
static void test_send_raw(void **state) {
  fake *f = *state;
  kx_client *c;
  kx_error err;
  int sfd = connect_fake(f, 5000, &c);
  static const uint8_t payload[] = {1, 2, 3, 4, 5};
  kx_frame fr;

  /* no token on the client: exactly the text given, duplicate keys and number spelling too */
  const char *dup = "{\"op\":\"export\",\"fps\":30.0,\"fps\":60}";
  assert_int_equal(kx_client_send_raw(c, dup, payload, sizeof payload, &err), 0);
  read_frame(sfd, &fr);
  assert_string_equal(fr.header, dup);
  assert_true(fr.payload_len == sizeof payload);
  assert_memory_equal(fr.payload, payload, sizeof payload);
  kx_frame_free(&fr);

  /* Refused before anything is written: the next frame read is the valid one after them. */
  assert_int_equal(kx_client_send_raw(c, "[1, 2]", NULL, 0, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  assert_non_null(strstr(err.message, "header"));
  assert_int_equal(kx_client_send_raw(c, "{\"op\":", NULL, 0, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_JSON);
  assert_int_equal(kx_client_send_raw(c, NULL, NULL, 0, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  assert_int_equal(kx_client_send_raw(c, "{}", NULL, 3, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  assert_non_null(strstr(err.message, "payload"));

  /* with a token (one that needs escaping): put first, the rest unchanged */
  assert_int_equal(kx_client_set_token(c, "a\"b\\", &err), 0);
  assert_int_equal(kx_client_send_raw(c, " {\"op\":\"ping\", \"x\":1e0}", NULL, 0, &err), 0);
  read_frame(sfd, &fr);
  assert_string_equal(fr.header, "{\"token\":\"a\\\"b\\\\\",\"op\":\"ping\", \"x\":1e0}");
  cJSON *h = cJSON_Parse(fr.header);
  assert_string_equal(cJSON_GetObjectItemCaseSensitive(h, "token")->valuestring, "a\"b\\");
  cJSON_Delete(h);
  assert_true(fr.payload_len == 0);
  kx_frame_free(&fr);
  assert_int_equal(kx_client_send_raw(c, "{ }", NULL, 0, &err), 0);
  read_frame(sfd, &fr);
  assert_string_equal(fr.header, "{\"token\":\"a\\\"b\\\\\" }");
  kx_frame_free(&fr);
  /* the header's own token wins */
  const char *own = "{\"op\":\"stats\",\"token\":\"mine\"}";
  assert_int_equal(kx_client_send_raw(c, own, NULL, 0, &err), 0);
  read_frame(sfd, &fr);
  assert_string_equal(fr.header, own);
  kx_frame_free(&fr);
  close(sfd);
  kx_client_close(c);
}

static void test_ping_stats_helpers(void **state) {
  fake *f = *state;
  kx_client *c;
  kx_error err;
  int sfd = connect_fake(f, 5000, &c);

  /* The replies are queued before the requests go out; the client reads them in order. */
  write_reply(sfd, "{\"ok\":true,\"version\":\"9.9.9\"}");
  write_reply(sfd, "{\"ok\":true,\"requests\":3,\"errors\":1}");
  write_reply(sfd,
              "{\"ok\":false,\"error\":{\"code\":\"unauthorized\",\"message\":\"token: wrong\"}}");
  write_reply(sfd, "{\"ok\":false,\"error\":{\"code\":\"from_the_future\",\"message\":\"m\"}}");
  char version[32];
  assert_int_equal(kx_client_ping(c, version, sizeof version, &err), 0);
  assert_string_equal(version, "9.9.9");
  char *text;
  assert_int_equal(kx_client_stats(c, &text, &err), 0);
  cJSON *st = cJSON_Parse(text);
  assert_true(cJSON_GetObjectItemCaseSensitive(st, "requests")->valuedouble == 3);
  assert_non_null(strchr(text, '\n')); /* formatted */
  cJSON_Delete(st);
  free(text);
  assert_int_equal(kx_client_stats(c, &text, &err), -1);
  assert_int_equal(err.code, KX_E_UNAUTHORIZED);
  assert_string_equal(err.message, "token: wrong");
  /* A code this build does not know keeps its name in the message. */
  assert_int_equal(kx_client_ping(c, version, sizeof version, &err), -1);
  assert_non_null(strstr(err.message, "from_the_future"));

  kx_frame fr;
  read_frame(sfd, &fr);
  assert_non_null(strstr(fr.header, "\"ping\""));
  cJSON *h = cJSON_ParseWithLength(fr.header, fr.header_len);
  assert_non_null(h);
  assert_null(cJSON_GetObjectItemCaseSensitive(h, "token")); /* the client has none */
  assert_null(cJSON_GetObjectItemCaseSensitive(h, "id"));
  cJSON_Delete(h);
  kx_frame_free(&fr);
  close(sfd);
  kx_client_close(c);
}

static void test_recv_timeout_and_bad_reply(void **state) {
  fake *f = *state;
  kx_client *c;
  kx_error err;
  int sfd = connect_fake(f, 100, &c);
  kx_reply r;
  /* Nothing is ever sent: the read gives up with io_error. */
  assert_int_equal(kx_client_recv_reply(c, &r, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(
      strstr(err.message, "no reply from the daemon within 100 ms (the request timeout"));

  /* Bytes that are not KXP1. */
  assert_true(write(sfd, "HTTP/1.1 400 Bad\r\n\r\n", 20) == 20);
  assert_int_equal(kx_client_recv_reply(c, &r, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_FRAME);
  assert_non_null(strstr(err.message, "magic"));
  close(sfd);
  kx_client_close(c);
}

/* The daemon answers too_large after the prefix and closes while the client is still
 * writing the payload: the send is not an io_error, the reply carries the daemon's code. */
static void test_daemon_closes_mid_write(void **state) {
  fake *f = *state;
  kx_client *c;
  kx_error err;
  const char *too_large = "{\"ok\":false,\"error\":{\"code\":\"too_large\",\"message\":"
                          "\"frame: payload_len 33554432 exceeds the limit of 1000 bytes\"}}";
  enum { N = 32 << 20 }; /* far more than a socket buffer holds */
  uint8_t *big = calloc(1, N);
  assert_non_null(big);
  kx_client_array arr = {.name = "x", .dtype = "|u1", .ndim = 1, .shape = {N}, .data = big};
  kx_export_opts o = {.skeleton = "somaskel30", .output = "a", .n_formats = -1};

  assert_int_equal(kx_client_connect_unix(f->path, 5000, &c, &err), 0);
  pid_t pid = fork();
  assert_true(pid >= 0);
  if (pid == 0) { /* the "daemon": read the prefix, answer, close with the rest unread */
    int sfd = accept(f->lfd, NULL, NULL);
    uint8_t prefix[KXP_PREFIX_LEN];
    size_t got = 0;
    while (sfd >= 0 && got < sizeof prefix) {
      ssize_t n = read(sfd, prefix + got, sizeof prefix - got);
      if (n <= 0)
        _exit(1);
      got += (size_t)n;
    }
    uint8_t *buf;
    size_t len;
    if (sfd < 0 || kx_reply_frame(too_large, strlen(too_large), &buf, &len) != 0 ||
        write(sfd, buf, len) != (ssize_t)len)
      _exit(1);
    _exit(0);
  }
  int rc = kx_client_send_export(c, &arr, 1, &o, &err);
  if (rc != 0)
    fail_msg("send: %s: %s", kx_code_name(err.code), err.message);
  kx_reply r;
  assert_int_equal(kx_client_recv_reply(c, &r, &err), 0);
  assert_false(r.ok);
  assert_int_equal(r.code, KX_E_TOO_LARGE);
  assert_non_null(strstr(r.message, "payload_len"));
  kx_reply_free(&r);
  /* The connection is over: a further request is a plain io_error. */
  assert_int_equal(kx_client_send_op(c, "ping", NULL, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "closed"));
  int status;
  assert_int_equal(waitpid(pid, &status, 0), pid);
  assert_true(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  kx_client_close(c);

  /* A daemon that closes without a word: the send fails with io_error, after a short wait. */
  assert_int_equal(kx_client_connect_unix(f->path, 5000, &c, &err), 0);
  int sfd = accept(f->lfd, NULL, NULL);
  assert_true(sfd >= 0);
  close(sfd);
  assert_int_equal(kx_client_send_export(c, &arr, 1, &o, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "closed"));
  kx_client_close(c);
  free(big);
}

/* ---- connect errors --------------------------------------------------- */

static void test_connect_missing_socket(void **state) {
  (void)state;
  kx_client *c = (kx_client *)&c; /* must be reset to NULL */
  kx_error err;
  const char *path = "/tmp/kxclient-test-no-such-dir/kimodo.sock";
  assert_int_equal(kx_client_connect_unix(path, 1000, &c, &err), -1);
  assert_null(c);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, path));
  assert_non_null(strstr(err.message, "No such file"));

  /* A path too long for sun_path is refused before any syscall. */
  char longp[200];
  memset(longp, 'a', sizeof longp - 1);
  longp[sizeof longp - 1] = '\0';
  assert_int_equal(kx_client_connect_unix(longp, 1000, &c, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
}

static void test_connect_refused_unix_and_tcp(void **state) {
  fake *f = *state;
  kx_client *c;
  kx_error err;
  /* A socket file with no listener behind it: refused. */
  char stale[96];
  snprintf(stale, sizeof stale, "%s/stale", f->dir);
  int s = socket(AF_UNIX, SOCK_STREAM, 0);
  struct sockaddr_un sa = {.sun_family = AF_UNIX};
  snprintf(sa.sun_path, sizeof sa.sun_path, "%s", stale);
  assert_int_equal(bind(s, (struct sockaddr *)&sa, sizeof sa), 0);
  close(s);
  assert_int_equal(kx_client_connect_unix(stale, 1000, &c, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, "refused"));
  unlink(stale);

  /* A TCP port that was free a moment ago (bound without listen, so nobody accepts). */
  int t = socket(AF_INET, SOCK_STREAM, 0);
  struct sockaddr_in in = {.sin_family = AF_INET, .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
  assert_int_equal(bind(t, (struct sockaddr *)&in, sizeof in), 0);
  socklen_t len = sizeof in;
  assert_int_equal(getsockname(t, (struct sockaddr *)&in, &len), 0);
  char addr[64];
  snprintf(addr, sizeof addr, "127.0.0.1:%d", ntohs(in.sin_port));
  assert_int_equal(kx_client_connect_tcp_addr(addr, 1000, &c, &err), -1);
  close(t);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  assert_non_null(strstr(err.message, addr));
  assert_non_null(strstr(err.message, "refused"));

  assert_int_equal(kx_client_connect_tcp_addr("no-port-here", 1000, &c, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test_setup_teardown(test_send_export_bytes_and_pipelined_replies, fake_setup,
                                      fake_teardown),
      cmocka_unit_test_setup_teardown(test_send_raw, fake_setup, fake_teardown),
      cmocka_unit_test_setup_teardown(test_ping_stats_helpers, fake_setup, fake_teardown),
      cmocka_unit_test_setup_teardown(test_recv_timeout_and_bad_reply, fake_setup, fake_teardown),
      cmocka_unit_test_setup_teardown(test_daemon_closes_mid_write, fake_setup, fake_teardown),
      cmocka_unit_test(test_connect_missing_socket),
      cmocka_unit_test_setup_teardown(test_connect_refused_unix_and_tcp, fake_setup, fake_teardown),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
