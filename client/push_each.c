/* push --each (push_each.h): each file is imported by the engine (kx_import_file) and its
 * motion's arrays sent on its own skeleton; at most WINDOW requests are in flight, so the
 * daemon's replies never back up and only one file is held in memory at a time. */
#include "push_each.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli_connect.h"
#include "convert_walk.h"
#include "export/bvh_kimodo.h"
#include "format_flags.h"
#include "import/import.h"
#include "import/input_budget.h"
#include "store/path.h"
#include "progress.h"

#define WINDOW 8

/* The arrays of the n motions of one file ([T,...] for one, stacked [n,T,...] for a
 * batch); owned holds the stacked copies. */
typedef struct each_arrays {
  int n;
  kx_client_array a[KX_MOTION_MAX_ARRAYS];
  void *owned[KX_MOTION_MAX_ARRAYS];
  float *kimodo_global; /* [n,T,J,3,3] for motions with kimodo_local, else NULL */
} each_arrays;

static void each_arrays_free(each_arrays *s) {
  for (int i = 0; i < s->n; i++) free(s->owned[i]);
  free(s->kimodo_global);
  s->kimodo_global = NULL;
  s->n = 0;
}

/* The data of array k (a known field, or extra k - 7) of motion m; NULL when absent. Where
 * the motion has Kimodo's float32 locals (SOMA 30 given as globals), those and their float32
 * FK (kg) are sent, as Kimodo's model output holds them, so the daemon's BVH is a plain
 * push's of the file. */
static const void *field(const kx_motion *m, const float *kg, int k, const char **name,
                         kx_dtype *dt, int *ndim, uint64_t *shape, size_t *nbytes) {
  const uint64_t T = (uint64_t)m->T, J = (uint64_t)m->J;
  static const char *const names[] = {"local_rot_mats",     "global_rot_mats", "posed_joints",
                                      "root_positions",     "smooth_root_pos", "foot_contacts",
                                      "global_root_heading"};
  const int kimodo = m->kimodo_local && kg;
  const void *d[] = {kimodo ? m->kimodo_local : m->local_rot_mats,
                     kimodo ? kg : m->global_rot_mats,
                     m->posed_joints,
                     m->root_positions,
                     m->smooth_root_pos,
                     m->foot_contacts,
                     m->global_root_heading};
  const int nd[] = {4, 4, 3, 2, 2, 2, 2};
  const uint64_t last[] = {3, 3, 3, 3, 3, (uint64_t)kx_motion_contacts_width(m), 2};
  if (k >= 7) {
    const kx_extra_array *e = &m->extras[k - 7];
    *name = e->name, *dt = e->dtype, *ndim = e->ndim, *nbytes = e->nbytes;
    memcpy(shape, e->shape, sizeof e->shape[0] * (size_t)e->ndim);
    return e->data;
  }
  *name = names[k];
  *dt = k == 5 ? KX_DT_B1 : KX_DT_F4;
  *ndim = nd[k];
  shape[0] = T;
  shape[1] = nd[k] == 2 ? last[k] : J;
  shape[2] = shape[3] = 3;
  *nbytes = (size_t)(T * (nd[k] == 2 ? last[k] : J * (nd[k] == 4 ? 9 : 3))) * (k == 5 ? 1 : 4);
  return d[k];
}

static int build_arrays(const kx_imported *im, each_arrays *s, kx_error *err) {
  memset(s, 0, sizeof *s);
  const kx_motion *m0 = &im->motions[0];
  const size_t rot = (size_t)m0->T * (size_t)m0->J * 9;
  if (m0->kimodo_local) {
    s->kimodo_global = malloc(sizeof(float) * rot * (size_t)im->n);
    if (!s->kimodo_global)
      return kx_fail(err, KX_E_INTERNAL, "out of memory for the global rotations");
    for (int b = 0; b < im->n; b++) {
      const kx_motion *m = &im->motions[b];
      if (m->kimodo_local && (size_t)m->T * (size_t)m->J * 9 == rot)
        kx_bvh_kimodo_globals(m->skel->parents, m->J, m->T, m->kimodo_local,
                              s->kimodo_global + rot * (size_t)b);
    }
  }
  for (int k = 0; k < 7 + m0->n_extras; k++) {
    const char *name;
    kx_dtype dt;
    int ndim;
    uint64_t shape[KX_MAX_DIMS];
    size_t nbytes;
    const void *data = field(m0, s->kimodo_global, k, &name, &dt, &ndim, shape, &nbytes);
    if (!data)
      continue;
    if (s->n == KX_MOTION_MAX_ARRAYS || (im->n > 1 && ndim + 1 > KX_MAX_DIMS))
      return kx_fail(err, KX_E_BAD_REQUEST, "%s: too many arrays or dimensions to send", name);
    kx_client_array *a = &s->a[s->n];
    a->name = name;
    a->dtype = kx_dtype_name(dt);
    a->ndim = ndim;
    memcpy(a->shape, shape, sizeof shape[0] * (size_t)ndim);
    a->data = data;
    if (im->n > 1) { /* a batch: the samples back to back */
      uint8_t *buf = malloc(nbytes * (size_t)im->n + 1);
      if (!buf)
        return kx_fail(err, KX_E_INTERNAL, "out of memory stacking %s", name);
      s->owned[s->n++] = buf; /* freed with the others, whatever happens below */
      for (int b = 0; b < im->n; b++) {
        const char *nb;
        kx_dtype db;
        int ndb;
        uint64_t sb[KX_MAX_DIMS];
        size_t bytes;
        const void *src = field(&im->motions[b],
                                s->kimodo_global ? s->kimodo_global + rot * (size_t)b : NULL, k,
                                &nb, &db, &ndb, sb, &bytes);
        if (!src || bytes != nbytes)
          return kx_fail(err, KX_E_BAD_SHAPE, "%s: sample %d differs from sample 0", name, b);
        memcpy(buf + nbytes * (size_t)b, src, nbytes);
      }
      a->ndim = ndim + 1;
      a->shape[0] = (uint64_t)im->n;
      memcpy(a->shape + 1, shape, sizeof shape[0] * (size_t)ndim);
      a->data = buf;
    } else {
      s->n++;
    }
  }
  return 0;
}

/* What build_arrays allocates for im: Kimodo's globals beside its locals, and a batch's
 * stacked copies. */
static uint64_t send_bytes(const kx_imported *im) {
  const kx_motion *m0 = &im->motions[0];
  const uint64_t n = (uint64_t)im->n;
  uint64_t total = m0->kimodo_local ? (uint64_t)m0->T * (uint64_t)m0->J * 9 * sizeof(float) * n : 0;
  for (int k = 0; n > 1 && k < 7 + m0->n_extras; k++) {
    const char *name;
    kx_dtype dt;
    int ndim;
    uint64_t shape[KX_MAX_DIMS];
    size_t nbytes;
    if (field(m0, NULL, k, &name, &dt, &ndim, shape, &nbytes))
      total += (uint64_t)nbytes * n;
  }
  return total;
}

/* The daemon's --max-payload as its ping describe says (0: it does not say), so a file over
 * it is refused here, named, instead of costing the connection. */
static uint64_t daemon_max_payload(kx_client *c) {
  kx_error err;
  kx_reply r;
  uint64_t max = 0;
  if (kx_client_send_raw(c, "{\"op\":\"ping\",\"describe\":true}", NULL, 0, &err) != 0 ||
      kx_client_recv_reply(c, &r, &err) != 0)
    return 0;
  cJSON *o = r.ok ? cJSON_Parse(r.json) : NULL;
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(cJSON_GetObjectItemCaseSensitive(o, "limits"),
                                                    "max_payload");
  if (cJSON_IsNumber(v) && v->valuedouble >= 1)
    max = (uint64_t)v->valuedouble;
  cJSON_Delete(o);
  kx_reply_free(&r);
  return max;
}

/* Imports input i and sends its request. 0 sent; -1 the file failed (err set; nothing
 * sent); -2 the transport failed. */
static int send_one(kx_client *c, const kx_input *in, const kx_push_each_opts *o,
                    const char *extra_json, uint64_t max_payload, uint64_t *input_left,
                    kx_error *err) {
  kx_import_options io = o->import;
  io.input_left = input_left;
  kx_imported im;
  if (kx_import_file(in->path, KX_IMPORT_AUTO, &io, &im, err) != 0)
    return -1;
  char stem[KX_PATH_MAX];
  each_arrays s = {0};
  int rc = -1;
  uint64_t payload = 0;
  if (snprintf(stem, sizeof stem, "%s%s%s", o->output ? o->output : "", o->output ? "/" : "",
               in->stem) >= (int)sizeof stem)
    kx_fail(err, KX_E_BAD_PATH, "%s: output stem too long", in->path);
  else if (kx_import_reserve(&io, &im, send_bytes(&im), "stacking the samples to send", err) == 0 &&
           build_arrays(&im, &s, err) == 0) {
    for (int k = 0; k < s.n; k++) {
      uint64_t n = 0;
      kx_shape_bytes(s.a[k].ndim, s.a[k].shape, kx_descr_itemsize(s.a[k].dtype), &n);
      payload += n;
    }
    kx_export_opts eo = {.skeleton = kx_skel_name(im.motions[0].skel->id),
                         .fps = im.motions[0].fps,
                         .output = stem,
                         .formats = o->n_formats >= 0 ? o->formats : NULL,
                         .n_formats = o->n_formats,
                         .compress = o->compress,
                         .extra_json = extra_json};
    if (max_payload > 0 && payload > max_payload)
      kx_fail(err, KX_E_TOO_LARGE,
              "%s: too_large: a payload of %llu bytes, over the daemon's "
              "--max-payload of %llu",
              in->path, (unsigned long long)payload, (unsigned long long)max_payload);
    else
      rc = kx_client_send_export(c, s.a, s.n, &eo, err) == 0 ? 0 : -2;
  }
  each_arrays_free(&s);
  kx_imported_free(&im);
  return rc;
}

/* Reads the reply for input i: its paths to stdout, or its error into the progress. */
static int recv_one(kx_client *c, const kx_input *in, kx_progress *p, int i, kx_error *err) {
  kx_reply r;
  if (kx_client_recv_reply(c, &r, err) < 0)
    return -1;
  char msg[sizeof err->message + 1100];
  if (r.ok) {
    for (int k = 0; k < r.n_paths; k++) printf("%s\n", r.paths[k]);
    kx_progress_file(p, i, NULL);
  } else {
    snprintf(msg, sizeof msg, "%s: %s: %s", in->path, r.code_name, r.message);
    kx_progress_file(p, i, msg);
  }
  kx_reply_free(&r);
  return 0;
}

/* One push --each run: the connection, the requests in flight (input indices in the order
 * sent, so the daemon's replies, in that order, are theirs), and per input whether it is
 * settled and what it took of the --max-input budget. */
typedef struct each_run {
  const kx_push_each_opts *o;
  kx_inputs *in;
  kx_progress p;
  kx_client *c;
  uint64_t max_payload, input_left;
  int pending[WINDOW], head, n_pending, n_clash;
  char *settled;
  uint64_t *taken;
} each_run;

static int pop_reply(each_run *r, kx_error *err) {
  const int i = r->pending[r->head];
  if (recv_one(r->c, &r->in->v[i], &r->p, i, err) != 0)
    return -1;
  r->settled[i] = 1;
  r->head = (r->head + 1) % WINDOW;
  r->n_pending--;
  return 0;
}

static void fail_file(each_run *r, int i, const kx_error *err) {
  char msg[sizeof err->message + KX_PATH_MAX + 32];
  if (strncmp(err->message, r->in->v[i].path, strlen(r->in->v[i].path)) == 0)
    snprintf(msg, sizeof msg, "%s", err->message);
  else
    snprintf(msg, sizeof msg, "%s: %s: %s", r->in->v[i].path, kx_code_name(err->code),
             err->message);
  kx_progress_file(&r->p, i, msg);
  r->settled[i] = 1;
}

/* The connection broke (the daemon closed it: a frame over its limits, busy, shutting down).
 * Its replies still on the way are read and given to their files; the first file left
 * without one is where sending resumes (next when none is), on a new connection, with the
 * budget of the unanswered given back (they are sent again). A file the connection breaks
 * at twice in a row fails with the transport error, so every break settles a file. Returns
 * the index to resume at; -1 to stop; -2 no new connection (it printed why). */
static int recover(each_run *r, int next, int *last_break, int stop, kx_error *err) {
  kx_error why = *err;
  while (r->n_pending > 0 && pop_reply(r, err) == 0) {
  }
  if (r->n_pending > 0 && r->pending[r->head] == *last_break) {
    fail_file(r, *last_break, &why);
    r->head = (r->head + 1) % WINDOW;
    r->n_pending--;
  }
  stop |= !r->o->keep_going && r->p.failed > r->n_clash;
  const int resume = r->n_pending > 0 ? r->pending[r->head] : next;
  for (; r->n_pending > 0; r->head = (r->head + 1) % WINDOW, r->n_pending--)
    kx_input_budget_give(&r->input_left, r->taken[r->pending[r->head]]);
  kx_client_close(r->c);
  r->c = NULL;
  if (stop || resume >= r->in->n)
    return -1;
  *last_break = resume;
  if (r->o->connect(r->o->connect_ctx, &r->c, err) != 0)
    return -2;
  r->max_payload = daemon_max_payload(r->c);
  return resume;
}

/* Sends input i, or settles it when it cannot be sent (sets *stop without --keep-going);
 * -1 when the connection broke. */
static int each_send(each_run *r, int i, const char *extra_json, int *stop, kx_error *err) {
  const uint64_t before = kx_input_budget_left(&r->input_left);
  int rc = send_one(r->c, &r->in->v[i], r->o, extra_json, r->max_payload, &r->input_left, err);
  r->taken[i] = before - kx_input_budget_left(&r->input_left);
  if (rc == -1) {
    fail_file(r, i, err);
    *stop |= !r->o->keep_going;
    return 0;
  }
  r->pending[(r->head + r->n_pending++) % WINDOW] = i;
  return rc == -2 ? -1 : 0;
}

/* Sends every input in turn, reading replies when the window is full, at a failure to
 * stop at, and at the end. 0, or 1 when the daemon could not be reached again. */
static int each_loop(each_run *r, const int *clash, const char *extra_json) {
  kx_error err = {0};
  const kx_inputs *in = r->in;
  int stop = 0, last_break = -1;
  for (int i = 0;;) {
    int broken = 0;
    if (i < in->n && !stop) {
      if (!r->settled[i] && (clash[i] >= 0 || in->v[i].error)) { /* refused unsent; no stop */
        if (in->v[i].error)
          kx_fail(&err, KX_E_IO_ERROR, "%s", in->v[i].error);
        else
          kx_inputs_clash_error(in, i, clash[i], &err);
        kx_progress_file(&r->p, i, err.message);
        r->settled[i] = 1;
        r->n_clash++;
      } else if (!r->settled[i]) {
        broken = each_send(r, i, extra_json, &stop, &err) != 0;
      }
      i++;
    } else if (r->n_pending == 0) {
      return 0;
    }
    const int drain = i >= in->n || stop;
    while (!broken && r->n_pending > 0 &&
           (drain || r->n_pending == WINDOW || (!r->o->keep_going && r->p.failed > r->n_clash))) {
      broken = pop_reply(r, &err) != 0;
      stop |= !r->o->keep_going && r->p.failed > r->n_clash;
    }
    if (broken && (i = recover(r, i, &last_break, stop, &err)) < 0)
      return i == -2;
  }
}

int kx_push_each(char **paths, int n_paths, const kx_push_each_opts *o) {
  kx_inputs in;
  kx_error err = {0};
  if (kx_inputs_collect(&in, paths, n_paths, "kimodo-export push", &err) != 0) {
    kx_cli_local_error(&err);
    kx_inputs_free(&in);
    return 1;
  }
  int *clash = NULL; /* inputs with one output stem: none of them is sent */
  if (kx_inputs_clashes(&in, NULL, &clash, &err) != 0) {
    kx_cli_local_error(&err);
    kx_inputs_free(&in);
    return 1;
  }
  char *extra_json = kx_format_flags_extra_json(o->options, o->reqopts);
  each_run r = {.o = o, .in = &in, .input_left = o->max_input}; /* one cap for all the files */
  r.settled = calloc((size_t)in.n + 1, 1);
  r.taken = calloc((size_t)in.n + 1, sizeof *r.taken);
  int status = 1;
  if (!extra_json || !r.settled || !r.taken || kx_progress_start(&r.p, "pushed", in.n) != 0) {
    fprintf(stderr, "kimodo-export: out of memory\n");
    goto out;
  }
  int lost = 1;
  if (o->connect(o->connect_ctx, &r.c, &err) == 0) { /* else it printed why */
    r.max_payload = daemon_max_payload(r.c);
    lost = each_loop(&r, clash, extra_json);
  }
  fflush(stdout);
  status = kx_progress_finish(&r.p);
  if (lost)
    status = 1;
out:
  kx_client_close(r.c);
  cJSON_free(extra_json);
  free(clash);
  free(r.settled);
  free(r.taken);
  kx_inputs_free(&in);
  return status;
}
