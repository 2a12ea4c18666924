/* The worker pool: many jobs submitted from the loop thread each run once on a worker
 * and complete once on the loop thread; the counters return to zero; close drains. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <sched.h>
#include <stdatomic.h>
#include <uv.h>

#include "pool.h"

#define N_JOBS 2000

typedef struct tjob {
  kx_pool_job job;
  atomic_int worked; /* times work ran */
  int done;          /* times done ran */
  uv_thread_t worker;
  uint64_t value;
  struct ctx *ctx;
} tjob;

typedef struct ctx {
  kx_pool pool;
  uv_thread_t loop_thread;
  tjob *jobs;
  int n_done;
  int done_off_loop; /* done ran on another thread */
  int close_from_done;
  int closed;
  size_t max_pending;
} ctx;

static void work(kx_pool_job *j) {
  tjob *t = (tjob *)j;
  atomic_fetch_add(&t->worked, 1);
  t->worker = uv_thread_self();
  uint64_t x = t->value; /* a little real work, so jobs overlap */
  for (int i = 0; i < 1000; i++)
    x = x * 6364136223846793005u + 1442695040888963407u;
  t->value = x;
}

static void on_closed(kx_pool *p) {
  ctx *c = (ctx *)p;
  c->closed++;
}

static void done(kx_pool_job *j) {
  tjob *t = (tjob *)j;
  ctx *c = t->ctx;
  uv_thread_t self = uv_thread_self();
  if (!uv_thread_equal(&self, &c->loop_thread))
    c->done_off_loop++;
  t->done++;
  c->n_done++;
  if (c->close_from_done && c->n_done == N_JOBS)
    kx_pool_close(&c->pool, on_closed);
}

static void submit_all(ctx *c, int n_workers) {
  uv_loop_t loop;
  assert_int_equal(uv_loop_init(&loop), 0);
  c->loop_thread = uv_thread_self();
  assert_int_equal(kx_pool_init(&c->pool, &loop, n_workers), 0);
  assert_int_equal(c->pool.n_threads, n_workers > 0 ? n_workers : kx_pool_default_workers());
  c->jobs = calloc(N_JOBS, sizeof *c->jobs);
  assert_non_null(c->jobs);
  for (int i = 0; i < N_JOBS; i++) {
    c->jobs[i].job.work = work;
    c->jobs[i].job.done = done;
    c->jobs[i].ctx = c;
    c->jobs[i].value = (uint64_t)i;
    kx_pool_submit(&c->pool, &c->jobs[i].job);
  }
  assert_int_equal(kx_pool_pending(&c->pool), N_JOBS);
  if (!c->close_from_done) {
    /* run until every completion came back, then close */
    while (c->n_done < N_JOBS)
      uv_run(&loop, UV_RUN_ONCE);
    assert_int_equal(kx_pool_pending(&c->pool), 0);
    assert_int_equal(kx_pool_queue_depth(&c->pool), 0);
    assert_int_equal(kx_pool_busy(&c->pool), 0);
    kx_pool_close(&c->pool, on_closed);
  }
  uv_run(&loop, UV_RUN_DEFAULT);
  assert_int_equal(c->closed, 1);
  assert_int_equal(uv_loop_close(&loop), 0); /* no handle left open */
}

static void check_exactly_once(ctx *c) {
  assert_int_equal(c->n_done, N_JOBS);
  assert_int_equal(c->done_off_loop, 0);
  for (int i = 0; i < N_JOBS; i++) {
    assert_int_equal(atomic_load(&c->jobs[i].worked), 1);
    assert_int_equal(c->jobs[i].done, 1);
    assert_int_not_equal(c->jobs[i].value, (uint64_t)i); /* work really ran on it */
    uv_thread_t w = c->jobs[i].worker;
    assert_false(uv_thread_equal(&w, &c->loop_thread));
  }
  assert_int_equal(kx_pool_queue_depth(&c->pool), 0);
  assert_int_equal(kx_pool_busy(&c->pool), 0);
  assert_int_equal(kx_pool_pending(&c->pool), 0);
}

static void test_many_jobs(void **state) {
  (void)state;
  ctx c;
  memset(&c, 0, sizeof c);
  submit_all(&c, 4);
  check_exactly_once(&c);
  free(c.jobs);
}

/* Closing from the last completion (what the daemon does on shutdown). */
static void test_close_from_done(void **state) {
  (void)state;
  ctx c;
  memset(&c, 0, sizeof c);
  c.close_from_done = 1;
  submit_all(&c, 3);
  check_exactly_once(&c);
  free(c.jobs);
}

/* Close with work still queued: the workers finish it first and every completion is
 * delivered before the pool reports closed. */
static void test_close_drains(void **state) {
  (void)state;
  ctx c;
  memset(&c, 0, sizeof c);
  uv_loop_t loop;
  assert_int_equal(uv_loop_init(&loop), 0);
  c.loop_thread = uv_thread_self();
  assert_int_equal(kx_pool_init(&c.pool, &loop, 2), 0);
  c.jobs = calloc(N_JOBS, sizeof *c.jobs);
  assert_non_null(c.jobs);
  for (int i = 0; i < N_JOBS; i++) {
    c.jobs[i].job.work = work;
    c.jobs[i].job.done = done;
    c.jobs[i].ctx = &c;
    c.jobs[i].value = (uint64_t)i;
    kx_pool_submit(&c.pool, &c.jobs[i].job);
  }
  kx_pool_close(&c.pool, on_closed); /* without running the loop first */
  uv_run(&loop, UV_RUN_DEFAULT);
  assert_int_equal(c.closed, 1);
  assert_int_equal(uv_loop_close(&loop), 0);
  check_exactly_once(&c);
  free(c.jobs);
}

static void test_default_workers(void **state) {
  (void)state;
  assert_true(kx_pool_default_workers() >= 1);
  /* The default follows the CPUs this process may use, not every online CPU: pinned to
   * one CPU, it is 1 (on a one-CPU machine this checks nothing more). */
  cpu_set_t all, one;
  assert_int_equal(sched_getaffinity(0, sizeof all, &all), 0);
  assert_int_equal(kx_pool_default_workers(), CPU_COUNT(&all) < 1024 ? CPU_COUNT(&all) : 1024);
  int first = 0;
  while (!CPU_ISSET(first, &all))
    first++;
  CPU_ZERO(&one);
  CPU_SET(first, &one);
  assert_int_equal(sched_setaffinity(0, sizeof one, &one), 0);
  int pinned = kx_pool_default_workers();
  assert_int_equal(sched_setaffinity(0, sizeof all, &all), 0);
  assert_int_equal(pinned, 1);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_default_workers),
      cmocka_unit_test(test_many_jobs),
      cmocka_unit_test(test_close_from_done),
      cmocka_unit_test(test_close_drains),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
