/* Worker pool; see pool.h. libuv's own threadpool (uv_queue_work) is shared with its fs
 * and DNS work and sized by an environment variable, so the daemon keeps its own: a
 * mutex-protected FIFO, a condition variable for idle workers, and a uv_async to wake
 * the loop for completions (uv_async_send coalesces, so the loop drains a list). */
#include "pool.h"

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "common/kx_spin.h"

/* libuv counts the CPUs this process may run on (its affinity mask), not every online one,
 * so `taskset` and CPU-pinned containers get a matching pool. */
int kx_pool_default_workers(void) {
  unsigned n = uv_available_parallelism(); /* at least 1 */
  return n < 1 ? 1 : n > 1024 ? 1024 : (int)n;
}

static void worker_main(void *arg) {
  kx_pool *p = arg;
  uv_mutex_lock(&p->mu);
  for (;;) {
    while (p->todo_head == NULL && !p->stopping) uv_cond_wait(&p->cv, &p->mu);
    kx_pool_job *job = p->todo_head;
    if (job == NULL)
      break; /* stopping and nothing left: drained */
    p->todo_head = job->next;
    if (p->todo_head == NULL)
      p->todo_tail = NULL;
    atomic_fetch_sub(&p->queue_depth, 1);
    atomic_fetch_add(&p->busy, 1);
    uv_mutex_unlock(&p->mu);

    kx_pool_fn done = job->done; /* a fanout helper may be gone once work returns */
    job->work(job);
    void (*after)(void *) = done != NULL ? job->after : NULL; /* read before it is queued */
    void *after_arg = job->after_arg;

    uv_mutex_lock(&p->mu);
    if (done == NULL) {
      atomic_fetch_sub(&p->busy, 1);
      continue;
    }
    job->next = NULL;
    if (p->done_tail != NULL)
      p->done_tail->next = job;
    else
      p->done_head = job;
    p->done_tail = job;
    /* under mu so that close() cannot uv_close the handle between push and send */
    uv_async_send(&p->async);
    if (after != NULL) { /* still counted busy, so a fanout does not count on this worker */
      uv_mutex_unlock(&p->mu);
      after(after_arg);
      uv_mutex_lock(&p->mu);
    }
    atomic_fetch_sub(&p->busy, 1);
  }
  uv_mutex_unlock(&p->mu);
}

static void drain_done(kx_pool *p) {
  uv_mutex_lock(&p->mu);
  kx_pool_job *job = p->done_head;
  p->done_head = p->done_tail = NULL;
  uv_mutex_unlock(&p->mu);
  while (job != NULL) {
    kx_pool_job *next = job->next;
    p->pending--;
    job->done(job); /* may free job, may submit more, may close the pool */
    job = next;
  }
}

static void on_async(uv_async_t *h) { drain_done(h->data); }

int kx_pool_init(kx_pool *p, uv_loop_t *loop, int n) {
  memset(p, 0, sizeof *p);
  if (n <= 0)
    n = kx_pool_default_workers();
  p->loop = loop;
  atomic_init(&p->queue_depth, 0);
  atomic_init(&p->busy, 0);
  int rc = uv_mutex_init(&p->mu);
  if (rc != 0)
    return rc;
  if ((rc = uv_cond_init(&p->cv)) != 0)
    goto fail_mu;
  if ((rc = uv_async_init(loop, &p->async, on_async)) != 0)
    goto fail_cv;
  p->async.data = p;
  p->threads = calloc((size_t)n, sizeof *p->threads);
  if (p->threads == NULL) {
    rc = UV_ENOMEM;
    goto fail_async;
  }
  for (; p->n_threads < n; p->n_threads++)
    if ((rc = uv_thread_create(&p->threads[p->n_threads], worker_main, p)) != 0)
      break;
  if (rc == 0)
    return 0;
  /* stop the threads that did start; the caller runs the loop to close the handle */
  kx_pool_close(p, NULL);
  return rc;
fail_async:
  uv_close((uv_handle_t *)&p->async, NULL);
fail_cv:
  uv_cond_destroy(&p->cv);
fail_mu:
  uv_mutex_destroy(&p->mu);
  p->closed = 1;
  return rc;
}

/* Under mu: job at the end of the queue. */
static void push_todo(kx_pool *p, kx_pool_job *job) {
  job->next = NULL;
  if (p->todo_tail != NULL)
    p->todo_tail->next = job;
  else
    p->todo_head = job;
  p->todo_tail = job;
  atomic_fetch_add(&p->queue_depth, 1);
}

/* The wake-up after the unlock: a worker woken under the lock would only block on it (a
 * second sleep and wake-up before it can take the job). */
void kx_pool_submit(kx_pool *p, kx_pool_job *job) {
  p->pending++;
  uv_mutex_lock(&p->mu);
  push_todo(p, job);
  uv_mutex_unlock(&p->mu);
  uv_cond_signal(&p->cv);
}

/* ---- one job's tasks on idle workers ----------------------------------------------- */

#define KX_POOL_SPIN_NS 50000

/* A spin holds a CPU that queued work (or the loop thread reading it) could use: with a
 * job waiting for a worker, a thread that waits sleeps at once. */
int kx_pool_spin_ok(void *pool) {
  kx_pool *p = pool;
  return atomic_load(&p->queue_depth) == 0;
}

struct fanout;
typedef struct fanout_helper {
  kx_pool_job job; /* first: the worker's pointer is the helper's */
  struct fanout *f;
} fanout_helper;

typedef struct fanout {
  void (*task)(void *arg, int i);
  void *arg;
  int n;
  atomic_int next; /* the next task index to claim */
  uv_mutex_t mu;
  uv_cond_t cv;
  atomic_int helpers_out; /* queued or running helpers, changed under mu */
  fanout_helper helpers[KX_POOL_FANOUT_MAX];
} fanout;

static void fanout_claim(fanout *f) {
  for (int i; (i = atomic_fetch_add(&f->next, 1)) < f->n;) f->task(f->arg, i);
}

static void fanout_help(kx_pool_job *job) {
  fanout *f = ((fanout_helper *)job)->f;
  fanout_claim(f);
  uv_mutex_lock(&f->mu); /* the caller frees f once helpers_out is 0 and mu is free */
  if (atomic_fetch_sub(&f->helpers_out, 1) == 1)
    uv_cond_signal(&f->cv);
  uv_mutex_unlock(&f->mu);
}

void kx_pool_fanout(kx_pool *p, int n, void (*task)(void *arg, int i), void *arg) {
  if (n <= 1) {
    if (n == 1)
      task(arg, 0);
    return;
  }
  fanout f = {.task = task, .arg = arg, .n = n};
  atomic_init(&f.next, 0);
  atomic_init(&f.helpers_out, 0);
  int ok = uv_mutex_init(&f.mu) == 0;
  if (ok && uv_cond_init(&f.cv) != 0) {
    uv_mutex_destroy(&f.mu);
    ok = 0;
  }
  int want = 0;
  if (ok) {
    uv_mutex_lock(&p->mu);
    /* idle: workers waiting for a job once the queued ones are taken; this one is busy */
    long idle =
        (long)p->n_threads - (long)atomic_load(&p->busy) - (long)atomic_load(&p->queue_depth);
    want = n - 1 < idle ? n - 1 : (int)(idle > 0 ? idle : 0);
    if (want > KX_POOL_FANOUT_MAX)
      want = KX_POOL_FANOUT_MAX;
    atomic_store(&f.helpers_out, want);
    for (int h = 0; h < want; h++) {
      f.helpers[h] = (fanout_helper){.job = {.work = fanout_help, .done = NULL}, .f = &f};
      push_todo(p, &f.helpers[h].job);
    }
    uv_mutex_unlock(&p->mu);
    for (int h = 0; h < want; h++) /* after the unlock, as in kx_pool_submit */
      uv_cond_signal(&p->cv);
  }
  fanout_claim(&f);
  if (!ok)
    return;
  /* A helper's last task is a fraction of a millisecond: spin on it first, the wake-up
   * from the condition variable costing tens of microseconds more. */
  kx_spin spin = kx_spin_start(KX_POOL_SPIN_NS, kx_pool_spin_ok, p);
  while (atomic_load(&f.helpers_out) > 0 && kx_spin_more(&spin)) {
  }
  uv_mutex_lock(&f.mu); /* also waits for the last helper's unlock */
  while (atomic_load(&f.helpers_out) > 0) uv_cond_wait(&f.cv, &f.mu);
  uv_mutex_unlock(&f.mu);
  uv_cond_destroy(&f.cv);
  uv_mutex_destroy(&f.mu);
}

size_t kx_pool_queue_depth(kx_pool *p) { return atomic_load(&p->queue_depth); }
size_t kx_pool_busy(kx_pool *p) { return atomic_load(&p->busy); }

static void on_async_closed(uv_handle_t *h) {
  kx_pool *p = h->data;
  uv_cond_destroy(&p->cv);
  uv_mutex_destroy(&p->mu);
  if (p->on_closed != NULL)
    p->on_closed(p);
}

void kx_pool_close(kx_pool *p, void (*on_closed)(kx_pool *)) {
  if (p->closed)
    return;
  p->closed = 1;
  p->on_closed = on_closed;
  uv_mutex_lock(&p->mu);
  p->stopping = 1;
  uv_cond_broadcast(&p->cv);
  uv_mutex_unlock(&p->mu);
  for (int i = 0; i < p->n_threads; i++) uv_thread_join(&p->threads[i]);
  free(p->threads);
  p->threads = NULL;
  p->n_threads = 0;
  /* completions the workers queued while we joined; their async wake-up would come
   * after the handle is closed, so deliver them now */
  drain_done(p);
  uv_close((uv_handle_t *)&p->async, on_async_closed);
}
