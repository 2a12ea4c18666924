/* End to end against a running daemon; see bench_e2e.h.
 *
 * Each client thread connects, does a few warm-up requests, waits at a barrier, then keeps
 * `depth` requests in flight (closed loop) or sends on a fixed schedule (rate mode). Latency
 * is from the send to the reply; in rate mode it is from the *scheduled* send time, so a
 * reply that comes late and delays the next send is charged to that next request too (no
 * coordinated omission). Files go to a ring of stems per client, with overwrite, so 100,000
 * requests do not fill the disk. */
#include "bench_e2e.h"

#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "bench_util.h"

typedef struct e2e_shared {
  const kxb_e2e_cfg *cfg;
  pthread_barrier_t start; /* every client connected and warmed up */
  pthread_barrier_t go;    /* t0 is set */
  atomic_long next;        /* request tickets handed out (requests mode) */
  atomic_long done;        /* replies received after the barrier */
  atomic_long errors;
  atomic_int stop; /* seconds mode: the deadline passed */
  double t0;       /* set by the main thread between the two barriers */
  pthread_mutex_t lock;
  char first_error[512];
} e2e_shared;

typedef struct e2e_thread {
  e2e_shared *sh;
  int index;
  double *lat; /* ms */
  size_t n_lat, cap_lat;
  double *elapsed; /* the replies' elapsed_ms (the daemon's own time), cap_lat of them */
  size_t n_elapsed;
  int failed; /* could not connect or lost the connection */
  char msg[512];
} e2e_thread;

static void note_error(e2e_shared *sh, const char *what, const char *msg) {
  atomic_fetch_add(&sh->errors, 1);
  pthread_mutex_lock(&sh->lock);
  if (sh->first_error[0] == '\0')
    snprintf(sh->first_error, sizeof sh->first_error, "%s: %s", what, msg);
  pthread_mutex_unlock(&sh->lock);
}

static int push_lat(e2e_thread *th, double ms) {
  if (th->n_lat == th->cap_lat) {
    size_t cap = th->cap_lat ? th->cap_lat * 2 : 4096;
    double *p = realloc(th->lat, cap * sizeof *p);
    if (p == NULL)
      return -1;
    th->lat = p;
    double *q = realloc(th->elapsed, cap * sizeof *q);
    if (q == NULL)
      return -1;
    th->elapsed = q;
    th->cap_lat = cap;
  }
  th->lat[th->n_lat++] = ms;
  return 0;
}

static int send_one(kx_client *cl, e2e_thread *th, long seq, kx_error *err) {
  const kxb_e2e_cfg *cfg = th->sh->cfg;
  char stem[128];
  /* the same stems for every run: files are replaced, not piled up */
  snprintf(stem, sizeof stem, "bench/c%03d_%02ld", th->index, seq % cfg->ring);
  kx_export_opts o = {.skeleton = cfg->clip->skeleton,
                      .output = stem,
                      .formats = cfg->formats,
                      .n_formats = cfg->n_formats,
                      .overwrite = 1};
  return kx_client_send_export(cl, cfg->clip->arrays, cfg->clip->n_arrays, &o, err);
}

/* Reads one reply; a daemon error counts, a transport error ends the thread. *elapsed_ms is
 * the reply's own figure (-1 when absent). */
static int recv_one(kx_client *cl, e2e_thread *th, double *elapsed_ms, kx_error *err) {
  kx_reply r;
  if (kx_client_recv_reply(cl, &r, err) < 0)
    return -1;
  if (!r.ok)
    note_error(th->sh, r.code_name, r.message);
  if (elapsed_ms)
    *elapsed_ms = r.elapsed_ms;
  kx_reply_free(&r);
  return 0;
}

/* Takes a ticket (requests mode) or checks the clock (seconds mode). */
static int more(e2e_shared *sh) {
  if (sh->cfg->requests > 0)
    return atomic_fetch_add(&sh->next, 1) < sh->cfg->requests;
  return !atomic_load(&sh->stop);
}

static void sleep_until(double t) {
  struct timespec ts = {.tv_sec = (time_t)t, .tv_nsec = (long)((t - (double)(time_t)t) * 1e9)};
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) != 0) {
  }
}

static void *client_main(void *arg) {
  e2e_thread *th = arg;
  e2e_shared *sh = th->sh;
  const kxb_e2e_cfg *cfg = sh->cfg;
  kx_error err = {0};
  kx_client *cl = NULL;
  kx_client_tls tls = {.ca_file = cfg->tls_ca, .server_name = "localhost"};
  int rc = cfg->unix_path ? kx_client_connect_unix(cfg->unix_path, 30000, &cl, &err)
           : cfg->tls_ca  ? kx_client_connect_tls_addr(cfg->tcp, &tls, 30000, &cl, &err)
                          : kx_client_connect_tcp_addr(cfg->tcp, 30000, &cl, &err);
  long seq = 0;
  for (int w = 0; rc == 0 && w < cfg->warmup; w++)
    if (send_one(cl, th, seq++, &err) < 0 || recv_one(cl, th, NULL, &err) < 0)
      rc = -1;
  if (rc < 0) {
    th->failed = 1;
    snprintf(th->msg, sizeof th->msg, "%s", err.message);
  }
  pthread_barrier_wait(&sh->start);
  pthread_barrier_wait(&sh->go);
  if (th->failed)
    goto out;

  int D = cfg->rate > 0 ? 1 : cfg->depth;
  double *sent = calloc((size_t)D, sizeof *sent); /* FIFO of send (or scheduled) times */
  if (sent == NULL) {
    th->failed = 1;
    goto out;
  }
  int head = 0, inflight = 0;
  double interval = cfg->rate > 0 ? (double)cfg->clients / cfg->rate : 0;
  double next_at = sh->t0 + interval * th->index / cfg->clients; /* spread the clients */
  for (;;) {
    while (inflight < D && more(sh)) {
      double ts;
      if (interval > 0) {
        sleep_until(next_at);
        ts = next_at;
        next_at += interval;
      } else {
        ts = kxb_now_s();
      }
      if (send_one(cl, th, seq++, &err) < 0)
        goto lost;
      sent[(head + inflight) % D] = ts;
      inflight++;
    }
    if (inflight == 0)
      break;
    double elapsed_ms;
    if (recv_one(cl, th, &elapsed_ms, &err) < 0)
      goto lost;
    double lat_ms = (kxb_now_s() - sent[head]) * 1e3;
    head = (head + 1) % D;
    inflight--;
    atomic_fetch_add(&sh->done, 1);
    if (push_lat(th, lat_ms) < 0)
      goto lost;
    if (elapsed_ms >= 0)
      th->elapsed[th->n_elapsed++] = elapsed_ms;
  }
  free(sent);
  goto out;
lost:
  free(sent);
  th->failed = 1;
  snprintf(th->msg, sizeof th->msg, "%s", err.message);
out:
  if (cl)
    kx_client_close(cl);
  return NULL;
}

typedef struct mem_mark {
  long at;
  long rss, hwm;
} mem_mark;

/* What the main thread reads around the run: the clock, CPU times, memory marks. */
typedef struct e2e_run {
  double t_start, t_end;
  double cpu0, cpu1, self0, self1; /* the daemon's (-1: no pid) and our own CPU seconds */
  mem_mark marks[5];
  int n_marks;
} e2e_run;

/* Releases the connected clients, takes the readings while they run, and joins them. */
static void e2e_measure(e2e_shared *sh, pthread_t *tid, int N, e2e_run *r) {
  const kxb_e2e_cfg *cfg = sh->cfg;
  pthread_barrier_wait(&sh->start); /* every client connected and warmed up */
  if (cfg->mem_marks && cfg->pid > 0) {
    kxb_proc_mem_kib(cfg->pid, &r->marks[0].rss, &r->marks[0].hwm);
    r->n_marks = 1;
  }
  r->cpu0 = cfg->pid > 0 ? kxb_proc_cpu_s(cfg->pid) : -1;
  r->self0 = kxb_proc_cpu_s(getpid());
  sh->t0 = kxb_now_s();
  pthread_barrier_wait(&sh->go);
  r->t_start = sh->t0;
  if (cfg->requests > 0) {
    /* start, middle, end (while the last clients are still busy) */
    long want[3] = {cfg->requests / 100, cfg->requests / 2, cfg->requests - cfg->requests / 200};
    for (int k = 0; cfg->mem_marks && cfg->pid > 0 && k < 3; k++) {
      while (atomic_load(&sh->done) < want[k]) {
        struct timespec ts = {0, 200000};
        nanosleep(&ts, NULL);
      }
      r->marks[r->n_marks].at = atomic_load(&sh->done);
      kxb_proc_mem_kib(cfg->pid, &r->marks[r->n_marks].rss, &r->marks[r->n_marks].hwm);
      r->n_marks++;
    }
  } else {
    sleep_until(r->t_start + cfg->seconds);
    atomic_store(&sh->stop, 1);
  }
  for (int i = 0; i < N; i++) pthread_join(tid[i], NULL);
  r->t_end = kxb_now_s();
  r->cpu1 = cfg->pid > 0 ? kxb_proc_cpu_s(cfg->pid) : -1;
  r->self1 = kxb_proc_cpu_s(getpid());
  if (cfg->mem_marks && cfg->pid > 0) {
    r->marks[r->n_marks].at = atomic_load(&sh->done);
    kxb_proc_mem_kib(cfg->pid, &r->marks[r->n_marks].rss, &r->marks[r->n_marks].hwm);
    r->n_marks++;
  }
}

/* Every client's samples in one array (*out, malloc'd; NULL when out of memory): the
 * latencies, or with `elapsed` the daemon's elapsed_ms. */
static void e2e_pooled(const e2e_thread *th, int N, int elapsed, size_t *n_out, double **out) {
  size_t n = 0;
  for (int i = 0; i < N; i++) n += elapsed ? th[i].n_elapsed : th[i].n_lat;
  double *all = malloc((n ? n : 1) * sizeof *all);
  size_t k = 0;
  for (int i = 0; i < N; i++) {
    size_t m = elapsed ? th[i].n_elapsed : th[i].n_lat;
    if (all)
      memcpy(all + k, elapsed ? th[i].elapsed : th[i].lat, m * sizeof *all);
    k += m;
  }
  *n_out = n;
  *out = all;
}

/* Prints the JSON line; the first error (escaped) is left in esc. Returns the failed
 * clients. */
static int e2e_print(const e2e_shared *sh, const e2e_thread *th, int N, const e2e_run *r, FILE *out,
                     char esc[600]) {
  const kxb_e2e_cfg *cfg = sh->cfg;
  int failed = 0;
  const char *fail_msg = "";
  for (int i = 0; i < N; i++) {
    if (th[i].failed && !failed)
      fail_msg = th[i].msg;
    failed += th[i].failed;
  }
  size_t total, n_el;
  double *all, *el;
  e2e_pooled(th, N, 0, &total, &all);
  double p50 = 0, p90 = 0, p99 = 0, pmax = 0;
  if (all && total > 0) {
    p50 = kxb_quantile(all, total, 0.50);
    p90 = kxb_quantile(all, total, 0.90);
    p99 = kxb_quantile(all, total, 0.99);
    pmax = all[total - 1];
  }
  /* the daemon's elapsed_ms: from the whole payload read to the reply built */
  e2e_pooled(th, N, 1, &n_el, &el);
  double el_p50 = -1, el_min = -1;
  if (el && n_el > 0) {
    el_p50 = kxb_quantile(el, n_el, 0.50);
    el_min = el[0];
  }
  free(el);
  free(all);
  double secs = r->t_end - r->t_start;
  double cpu_per_req =
      (r->cpu0 >= 0 && r->cpu1 >= 0 && total > 0) ? (r->cpu1 - r->cpu0) / (double)total : -1;
  double client_per_req = total > 0 ? (r->self1 - r->self0) / (double)total : -1;
  fprintf(out,
          "{\"kind\":\"e2e\",\"label\":\"%s\",\"transport\":\"%s\",\"clients\":%d,\"depth\":%d,"
          "\"rate\":%.1f,\"requests\":%zu,\"seconds\":%.3f,\"rps\":%.1f,\"p50_ms\":%.3f,"
          "\"p90_ms\":%.3f,\"p99_ms\":%.3f,\"max_ms\":%.3f,\"cpu_s_per_req\":%.6f,"
          "\"client_cpu_s_per_req\":%.6f,\"elapsed_p50_ms\":%.4f,\"elapsed_min_ms\":%.4f,"
          "\"errors\":%ld,\"failed_clients\":%d",
          cfg->label,
          cfg->unix_path ? "unix"
          : cfg->tls_ca  ? "tls"
                         : "tcp",
          N, cfg->rate > 0 ? 1 : cfg->depth, cfg->rate, total, secs, total / secs, p50, p90, p99,
          pmax, cpu_per_req, client_per_req, el_p50, el_min, atomic_load(&sh->errors), failed);
  if (r->n_marks > 0) {
    fprintf(out, ",\"mem\":[");
    for (int i = 0; i < r->n_marks; i++)
      fprintf(out, "%s{\"at\":%ld,\"rss_kib\":%ld,\"hwm_kib\":%ld}", i ? "," : "", r->marks[i].at,
              r->marks[i].rss, r->marks[i].hwm);
    fprintf(out, "]");
  }
  const char *e = sh->first_error[0] ? sh->first_error : fail_msg;
  size_t j = 0;
  for (; *e && j < 600 - 2; e++)
    if (*e != '"' && *e != '\\' && (unsigned char)*e >= 0x20)
      esc[j++] = *e;
  esc[j] = '\0';
  fprintf(out, ",\"first_error\":\"%s\"}\n", esc);
  fflush(out);
  return failed;
}

int kxb_run_e2e(const kxb_e2e_cfg *cfg, FILE *out, kx_error *err) {
  int N = cfg->clients;
  e2e_shared sh;
  memset(&sh, 0, sizeof sh);
  sh.cfg = cfg;
  pthread_barrier_init(&sh.start, NULL, (unsigned)N + 1);
  pthread_barrier_init(&sh.go, NULL, (unsigned)N + 1);
  pthread_mutex_init(&sh.lock, NULL);
  e2e_thread *th = calloc((size_t)N, sizeof *th);
  pthread_t *tid = calloc((size_t)N, sizeof *tid);
  if (th == NULL || tid == NULL) {
    free(th);
    free(tid);
    return kx_fail(err, KX_E_INTERNAL, "bench: out of memory");
  }
  for (int i = 0; i < N; i++) {
    th[i].sh = &sh;
    th[i].index = i;
    pthread_create(&tid[i], NULL, client_main, &th[i]);
  }
  e2e_run r = {0};
  e2e_measure(&sh, tid, N, &r);
  char esc[600];
  int failed = e2e_print(&sh, th, N, &r, out, esc);
  for (int i = 0; i < N; i++) {
    free(th[i].lat);
    free(th[i].elapsed);
  }
  free(th);
  free(tid);
  pthread_barrier_destroy(&sh.start);
  pthread_barrier_destroy(&sh.go);
  pthread_mutex_destroy(&sh.lock);
  return (failed || atomic_load(&sh.errors))
             ? kx_fail(err, KX_E_IO_ERROR, "e2e %s: %d client(s) failed, %ld error replies: %s",
                       cfg->label, failed, atomic_load(&sh.errors), esc)
             : 0;
}
