/* The worker pool: many jobs submitted from the loop thread each run once on a worker
 * and complete once on the loop thread; the counters return to zero; close drains. A job's
 * fanout runs every task once, on idle workers too, and returns only after the last; a
 * job's after hook runs once on a worker. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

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
  for (int i = 0; i < 1000; i++) x = x * 6364136223846793005u + 1442695040888963407u;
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
    while (c->n_done < N_JOBS) uv_run(&loop, UV_RUN_ONCE);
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

/* A job's after hook: once per job, on a worker, and all of them run by the time the pool
 * is closed (the daemon's release of replaced files relies on both). */
typedef struct after_mark {
  atomic_int runs;
  atomic_int on_loop; /* ran on the loop thread */
  uv_thread_t loop_thread;
} after_mark;

static void after_hook(void *arg) {
  after_mark *m = arg;
  uv_thread_t self = uv_thread_self();
  atomic_fetch_add(&m->runs, 1);
  if (uv_thread_equal(&self, &m->loop_thread))
    atomic_fetch_add(&m->on_loop, 1);
}

static void test_after_hook(void **state) {
  (void)state;
  ctx c;
  memset(&c, 0, sizeof c);
  after_mark *marks = calloc(N_JOBS, sizeof *marks);
  assert_non_null(marks);
  uv_loop_t loop;
  assert_int_equal(uv_loop_init(&loop), 0);
  c.loop_thread = uv_thread_self();
  assert_int_equal(kx_pool_init(&c.pool, &loop, 2), 0);
  c.jobs = calloc(N_JOBS, sizeof *c.jobs);
  assert_non_null(c.jobs);
  for (int i = 0; i < N_JOBS; i++) {
    marks[i].loop_thread = c.loop_thread;
    c.jobs[i].job =
        (kx_pool_job){.work = work, .done = done, .after = after_hook, .after_arg = &marks[i]};
    c.jobs[i].ctx = &c;
    c.jobs[i].value = (uint64_t)i;
    kx_pool_submit(&c.pool, &c.jobs[i].job);
  }
  while (c.n_done < N_JOBS) uv_run(&loop, UV_RUN_ONCE);
  kx_pool_close(&c.pool, on_closed);
  uv_run(&loop, UV_RUN_DEFAULT);
  assert_int_equal(uv_loop_close(&loop), 0);
  check_exactly_once(&c);
  for (int i = 0; i < N_JOBS; i++) {
    assert_int_equal(atomic_load(&marks[i].runs), 1);
    assert_int_equal(atomic_load(&marks[i].on_loop), 0);
  }
  free(marks);
  free(c.jobs);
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

/* ---- fanout ---------------------------------------------------------------------------- */

#define FAN_TASKS 8
#define FAN_JOBS 300

typedef struct fjob {
  kx_pool_job job;
  kx_pool *pool;
  int n_tasks;
  atomic_int ran[FAN_TASKS];
  atomic_int running;     /* tasks inside task() now */
  atomic_int peak;        /* most tasks inside task() at once */
  int all_done_at_return; /* every task had returned when kx_pool_fanout did */
  int wait_for_company;   /* task 0 waits (up to 10 s) for a task on another thread */
  int done;
} fjob;

static void fan_task(void *arg, int i) {
  fjob *f = arg;
  int now = atomic_fetch_add(&f->running, 1) + 1;
  for (int p = atomic_load(&f->peak);
       now > p && !atomic_compare_exchange_weak(&f->peak, &p, now);) {
  }
  if (f->wait_for_company && i == 0)
    for (int k = 0; k < 10000 && atomic_load(&f->peak) < 2; k++) {
      struct timespec ts = {0, 1000000};
      nanosleep(&ts, NULL);
    }
  atomic_fetch_add(&f->ran[i], 1);
  atomic_fetch_sub(&f->running, 1);
}

static void fan_work(kx_pool_job *j) {
  fjob *f = (fjob *)j;
  kx_pool_fanout(f->pool, f->n_tasks, fan_task, f);
  int all = 1;
  for (int i = 0; i < f->n_tasks; i++) all &= atomic_load(&f->ran[i]) == 1;
  f->all_done_at_return = all && atomic_load(&f->running) == 0;
}

static int fan_done_count;
static void fan_done(kx_pool_job *j) {
  ((fjob *)j)->done++;
  fan_done_count++;
}

/* Runs n jobs of n_tasks tasks each on a pool of `workers`; returns the jobs. */
static fjob *run_fanouts(int workers, int n, int n_tasks, int wait_for_company) {
  uv_loop_t loop;
  kx_pool pool;
  assert_int_equal(uv_loop_init(&loop), 0);
  assert_int_equal(kx_pool_init(&pool, &loop, workers), 0);
  fjob *jobs = calloc((size_t)n, sizeof *jobs);
  assert_non_null(jobs);
  fan_done_count = 0;
  for (int i = 0; i < n; i++) {
    jobs[i].job.work = fan_work;
    jobs[i].job.done = fan_done;
    jobs[i].pool = &pool;
    jobs[i].n_tasks = n_tasks;
    jobs[i].wait_for_company = wait_for_company;
    kx_pool_submit(&pool, &jobs[i].job);
  }
  while (fan_done_count < n) uv_run(&loop, UV_RUN_ONCE);
  assert_int_equal(kx_pool_pending(&pool), 0);
  assert_int_equal(kx_pool_queue_depth(&pool), 0); /* helpers leave no count behind */
  /* a helper counts itself idle only after its fanout's caller may have returned: wait
   * (bounded) for it to get there */
  for (int i = 0; i < 20000 && kx_pool_busy(&pool) != 0; i++) usleep(100);
  assert_int_equal(kx_pool_busy(&pool), 0);
  kx_pool_close(&pool, NULL);
  uv_run(&loop, UV_RUN_DEFAULT);
  assert_int_equal(uv_loop_close(&loop), 0);
  for (int i = 0; i < n; i++) {
    assert_int_equal(jobs[i].done, 1); /* helpers have no completion of their own */
    assert_true(jobs[i].all_done_at_return);
  }
  return jobs;
}

/* One job on an otherwise idle pool: an idle worker takes part. */
static void test_fanout_uses_idle_workers(void **state) {
  (void)state;
  fjob *jobs = run_fanouts(3, 1, FAN_TASKS, 1);
  assert_true(atomic_load(&jobs[0].peak) >= 2);
  free(jobs);
}

/* With no other worker the tasks run on the job's own thread, one after another. */
static void test_fanout_alone(void **state) {
  (void)state;
  fjob *jobs = run_fanouts(1, 3, FAN_TASKS, 0);
  for (int i = 0; i < 3; i++) assert_int_equal(atomic_load(&jobs[i].peak), 1);
  free(jobs);
}

/* Many jobs fanning out on a busy pool: every task once, every job once, nothing left. */
static void test_fanout_busy_pool(void **state) {
  (void)state;
  free(run_fanouts(3, FAN_JOBS, 4, 0));
  free(run_fanouts(2, FAN_JOBS, 1, 0));
}

/* A worker may spin only while no job waits for a worker. */
static atomic_int gate_open, gate_entered;
static void gated_work(kx_pool_job *j) {
  (void)j;
  atomic_store(&gate_entered, 1);
  for (int k = 0; k < 10000 && !atomic_load(&gate_open); k++) {
    struct timespec ts = {0, 1000000};
    nanosleep(&ts, NULL);
  }
}
static int gated_done_count;
static void gated_done(kx_pool_job *j) {
  (void)j;
  gated_done_count++;
}

static void test_spin_ok(void **state) {
  (void)state;
  uv_loop_t loop;
  kx_pool pool;
  assert_int_equal(uv_loop_init(&loop), 0);
  assert_int_equal(kx_pool_init(&pool, &loop, 1), 0);
  assert_true(kx_pool_spin_ok(&pool));
  kx_pool_job a = {.work = gated_work, .done = gated_done};
  kx_pool_job b = {.work = gated_work, .done = gated_done};
  atomic_store(&gate_open, 0);
  atomic_store(&gate_entered, 0);
  gated_done_count = 0;
  kx_pool_submit(&pool, &a);
  for (int k = 0; k < 10000 && !atomic_load(&gate_entered); k++) usleep(1000);
  assert_true(atomic_load(&gate_entered));
  kx_pool_submit(&pool, &b); /* the only worker is in a: b waits */
  assert_false(kx_pool_spin_ok(&pool));
  atomic_store(&gate_open, 1);
  while (gated_done_count < 2) uv_run(&loop, UV_RUN_ONCE);
  assert_true(kx_pool_spin_ok(&pool));
  kx_pool_close(&pool, NULL);
  uv_run(&loop, UV_RUN_DEFAULT);
  assert_int_equal(uv_loop_close(&loop), 0);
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
  while (!CPU_ISSET(first, &all)) first++;
  CPU_ZERO(&one);
  CPU_SET(first, &one);
  assert_int_equal(sched_setaffinity(0, sizeof one, &one), 0);
  int pinned = kx_pool_default_workers();
  assert_int_equal(sched_setaffinity(0, sizeof all, &all), 0);
  assert_int_equal(pinned, 1);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_spin_ok),      cmocka_unit_test(test_default_workers),
      cmocka_unit_test(test_many_jobs),    cmocka_unit_test(test_close_from_done),
      cmocka_unit_test(test_close_drains), cmocka_unit_test(test_fanout_uses_idle_workers),
      cmocka_unit_test(test_fanout_alone), cmocka_unit_test(test_fanout_busy_pool),
      cmocka_unit_test(test_after_hook),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
