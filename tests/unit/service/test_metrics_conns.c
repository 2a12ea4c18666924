/* The metrics front's connections on socketpairs: a connection past its deadline is shut
 * down (its peer reads the end), once; a reply gives a new deadline; at the cap the oldest
 * idle one goes, never a busy one nor the newcomer; next is the earliest live deadline. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>
#include <sys/socket.h>
#include <unistd.h>

#include "metrics_conns.h"

#define N 6

typedef struct pairs {
  int ours[N], peer[N];
} pairs;

static void open_pairs(pairs *p) {
  for (int i = 0; i < N; i++) {
    int sv[2];
    assert_int_equal(socketpair(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK, 0, sv), 0);
    p->ours[i] = sv[0];
    p->peer[i] = sv[1];
  }
}

static void close_pairs(pairs *p) {
  for (int i = 0; i < N; i++) {
    close(p->ours[i]);
    close(p->peer[i]);
  }
}

/* 1: the peer reads the end (shut down); 0: nothing to read yet (still open). */
static int is_shut(int peer) {
  char c;
  ssize_t n = recv(peer, &c, 1, MSG_DONTWAIT);
  return n == 0;
}

static void test_deadlines(void **state) {
  (void)state;
  pairs p;
  open_pairs(&p);
  kx_mconns s;
  kx_mconns_init(&s, 64, 1000);
  kx_mconn *a = kx_mconns_open(&s, p.ours[0], 100);
  kx_mconn *b = kx_mconns_open(&s, p.ours[1], 600);
  assert_non_null(a);
  assert_non_null(b);
  assert_int_equal(kx_mconns_next(&s), 1100);
  assert_int_equal(kx_mconns_expire(&s, 1099), 0);
  assert_int_equal(is_shut(p.peer[0]), 0);
  kx_mconns_request(a); /* busy does not stop the deadline */
  assert_int_equal(kx_mconns_expire(&s, 1100), 1);
  assert_int_equal(is_shut(p.peer[0]), 1);
  assert_int_equal(is_shut(p.peer[1]), 0);
  assert_int_equal(kx_mconns_next(&s), 1600); /* the shut one no longer counts */
  kx_mconns_replied(&s, b, 1500);             /* a reply: a new deadline */
  assert_int_equal(kx_mconns_next(&s), 2500);
  assert_int_equal(kx_mconns_expire(&s, 2000), 0);
  assert_int_equal(kx_mconns_expire(&s, 2500), 1);
  assert_int_equal(kx_mconns_expire(&s, 9999), 0); /* each once */
  assert_int_equal((int)s.timed_out, 2);
  assert_int_equal(kx_mconns_next(&s), 0);
  kx_mconns_closed(&s, a);
  kx_mconns_closed(&s, b);
  assert_int_equal(s.n, 0);
  assert_null(s.head);
  assert_null(s.tail);
  close_pairs(&p);
}

static void test_cap_evicts_oldest_idle(void **state) {
  (void)state;
  pairs p;
  open_pairs(&p);
  kx_mconns s;
  kx_mconns_init(&s, 4, 5000);
  kx_mconn *c[N];
  c[0] = kx_mconns_open(&s, p.ours[0], 0);
  c[1] = kx_mconns_open(&s, p.ours[1], 1);
  c[2] = kx_mconns_open(&s, p.ours[2], 2);
  kx_mconns_request(c[0]); /* busy: kept */
  for (int i = 0; i < 3; i++) assert_int_equal(is_shut(p.peer[i]), 0);
  c[3] = kx_mconns_open(&s, p.ours[3], 3); /* the cap: the oldest idle one, c[1], goes */
  assert_int_equal(is_shut(p.peer[0]), 0);
  assert_int_equal(is_shut(p.peer[1]), 1);
  assert_int_equal(is_shut(p.peer[2]), 0);
  assert_int_equal(is_shut(p.peer[3]), 0);
  assert_int_equal((int)s.evicted, 1);
  kx_mconns_closed(&s, c[1]);
  c[4] = kx_mconns_open(&s, p.ours[4], 4); /* the cap again: c[2] */
  assert_int_equal(is_shut(p.peer[2]), 1);
  /* everyone else busy: the newcomer stays, nothing goes */
  kx_mconns_request(c[3]);
  kx_mconns_request(c[4]);
  kx_mconns_closed(&s, c[2]);
  c[5] = kx_mconns_open(&s, p.ours[5], 5);
  kx_mconns_request(c[5]);
  kx_mconns_closed(&s, c[0]);
  kx_mconns_replied(&s, c[3], 6);
  assert_int_equal((int)s.evicted, 2);
  assert_int_equal(s.n, 3);
  for (int i = 3; i < N; i++) assert_int_equal(is_shut(p.peer[i]), 0);
  kx_mconns_closed(&s, c[4]);
  kx_mconns_closed(&s, c[3]);
  kx_mconns_closed(&s, c[5]);
  assert_int_equal(s.n, 0);
  close_pairs(&p);
}

static void test_cap_all_busy_keeps_newcomer(void **state) {
  (void)state;
  pairs p;
  open_pairs(&p);
  kx_mconns s;
  kx_mconns_init(&s, 2, 5000);
  kx_mconn *a = kx_mconns_open(&s, p.ours[0], 0);
  kx_mconns_request(a);
  kx_mconn *b = kx_mconns_open(&s, p.ours[1], 1); /* at the cap, a busy: nothing goes */
  assert_int_equal(is_shut(p.peer[0]), 0);
  assert_int_equal(is_shut(p.peer[1]), 0);
  assert_int_equal((int)s.evicted, 0);
  kx_mconns_closed(&s, b);
  kx_mconns_closed(&s, a);
  close_pairs(&p);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_deadlines),
      cmocka_unit_test(test_cap_evicts_oldest_idle),
      cmocka_unit_test(test_cap_all_busy_keeps_newcomer),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
