/* A fixed pool of worker threads. Jobs are submitted from the loop thread, run on a
 * worker, and their completion callback runs back on the loop thread (a completed-job
 * queue drained from a uv_async). Jobs are intrusive: embed a kx_pool_job in your own
 * struct and recover it with container_of-style arithmetic. */
#ifndef KX_POOL_H
#define KX_POOL_H

#include <stdatomic.h>
#include <stddef.h>
#include <uv.h>

typedef struct kx_pool_job kx_pool_job;
typedef void (*kx_pool_fn)(kx_pool_job *job);

struct kx_pool_job {
  kx_pool_fn work; /* on a worker thread */
  kx_pool_fn done; /* on the loop thread, exactly once, after work returned; NULL for the
                      helpers kx_pool_fanout queues, which have no completion */
  /* optional: on the worker, once the completion is queued (the job itself may be gone
   * by then, so it gets only after_arg): work that need not delay the reply */
  void (*after)(void *arg);
  void *after_arg;
  kx_pool_job *next;
};

typedef struct kx_pool {
  uv_loop_t *loop;
  uv_async_t async;
  uv_mutex_t mu;
  uv_cond_t cv;
  uv_thread_t *threads;
  int n_threads;
  kx_pool_job *todo_head, *todo_tail; /* under mu */
  kx_pool_job *done_head, *done_tail; /* under mu */
  int stopping;                       /* under mu */
  int closed;
  size_t pending;            /* loop thread: submitted, done not yet called */
  atomic_size_t queue_depth; /* waiting for a worker */
  atomic_size_t busy;        /* workers running a job */
  void (*on_closed)(struct kx_pool *);
} kx_pool;

/* Worker count from the machine: the CPUs this process may run on (uv_available_parallelism),
 * from 1 to 1024 (the --workers range). */
int kx_pool_default_workers(void);
/* Starts n workers (n <= 0: kx_pool_default_workers()). Returns 0 or a libuv error. */
int kx_pool_init(kx_pool *p, uv_loop_t *loop, int n);
/* Loop thread only; not after kx_pool_close. */
void kx_pool_submit(kx_pool *p, kx_pool_job *job);
/* On a worker, inside a job's work: runs task(arg, i) for every i in [0, n) on this thread
 * and on the workers that are idle right now (none is taken from queued jobs, which keep
 * their place), and returns when every call has returned. With no idle worker the tasks
 * run here, one after another. At most KX_POOL_FANOUT_MAX helpers. */
#define KX_POOL_FANOUT_MAX 16
void kx_pool_fanout(kx_pool *p, int n, void (*task)(void *arg, int i), void *arg);
/* Whether a worker waiting for another's short step may spin: no job is waiting for a
 * worker (any thread). */
int kx_pool_spin_ok(void *pool);
size_t kx_pool_queue_depth(kx_pool *p);
size_t kx_pool_busy(kx_pool *p);
static inline size_t kx_pool_pending(const kx_pool *p) { return p->pending; }
/* Loop thread: lets the workers finish every queued job, joins them, delivers the
 * remaining completions, then closes the async handle; on_closed (may be NULL) runs when
 * the handle is closed, after which the pool's memory may be freed. Safe to call from a
 * done callback. */
void kx_pool_close(kx_pool *p, void (*on_closed)(kx_pool *));

#endif
