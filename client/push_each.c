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

/* Imports input i and sends its request. 0 sent; -1 the file failed (err set; nothing
 * sent); -2 the transport failed. */
static int send_one(kx_client *c, const kx_input *in, const kx_push_each_opts *o,
                    const char *extra_json, uint64_t *input_left, kx_error *err) {
  kx_import_options io = o->import;
  io.input_left = input_left;
  kx_imported im;
  if (kx_import_file(in->path, KX_IMPORT_AUTO, &io, &im, err) != 0)
    return -1;
  char stem[KX_PATH_MAX];
  each_arrays s = {0};
  int rc = -1;
  if (snprintf(stem, sizeof stem, "%s%s%s", o->output ? o->output : "", o->output ? "/" : "",
               in->stem) >= (int)sizeof stem)
    kx_fail(err, KX_E_BAD_PATH, "%s: output stem too long", in->path);
  else if (build_arrays(&im, &s, err) == 0) {
    kx_export_opts eo = {.skeleton = kx_skel_name(im.motions[0].skel->id),
                         .fps = im.motions[0].fps,
                         .output = stem,
                         .formats = o->n_formats >= 0 ? o->formats : NULL,
                         .n_formats = o->n_formats,
                         .compress = o->compress,
                         .extra_json = extra_json};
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
  uint64_t input_left = o->max_input; /* one cap for all the files */
  kx_client *c = NULL;
  kx_progress p;
  int status = 1;
  if (!extra_json || kx_progress_start(&p, "pushed", in.n) != 0) {
    fprintf(stderr, "kimodo-export: out of memory\n");
    goto out;
  }
  if (o->connect(o->connect_ctx, &c, &err) != 0) { /* it printed why */
    kx_progress_finish(&p);
    goto out;
  }
  int pending[WINDOW], head = 0, n_pending = 0, broken = 0, stop = 0, n_clash = 0;
  for (int i = 0; i < in.n && !stop && !broken; i++) {
    if (clash[i] >= 0 || in.v[i].error) { /* refused before anything is sent; no stop */
      if (in.v[i].error)
        kx_fail(&err, KX_E_IO_ERROR, "%s", in.v[i].error);
      else
        kx_inputs_clash_error(&in, i, clash[i], &err);
      kx_progress_file(&p, i, err.message);
      n_clash++;
      continue;
    }
    int rc = send_one(c, &in.v[i], o, extra_json, &input_left, &err);
    if (rc == -1) {
      kx_progress_file(&p, i, err.message);
      stop = !o->keep_going;
    } else if (rc == -2) {
      broken = 1; /* counted failed with those in flight */
      pending[(head + n_pending++) % WINDOW] = i;
    } else {
      pending[(head + n_pending++) % WINDOW] = i;
    }
    /* a full window, or a failure to stop at: read replies before sending more */
    while (!broken && n_pending > 0 &&
           (n_pending == WINDOW || (!o->keep_going && p.failed > n_clash))) {
      if (recv_one(c, &in.v[pending[head]], &p, pending[head], &err) != 0)
        broken = 1;
      else
        head = (head + 1) % WINDOW, n_pending--;
      stop |= !o->keep_going && p.failed > n_clash;
    }
  }
  while (!broken && n_pending > 0) {
    if (recv_one(c, &in.v[pending[head]], &p, pending[head], &err) != 0)
      broken = 1;
    else
      head = (head + 1) % WINDOW, n_pending--;
  }
  if (broken) {
    char msg[sizeof err.message + 64];
    snprintf(msg, sizeof msg, "%s: %s", kx_code_name(err.code), err.message);
    for (; n_pending > 0; head = (head + 1) % WINDOW, n_pending--)
      kx_progress_file(&p, pending[head], msg);
    kx_cli_local_error(&err);
  }
  fflush(stdout);
  status = kx_progress_finish(&p);
  if (broken)
    status = 1;
out:
  kx_client_close(c);
  cJSON_free(extra_json);
  free(clash);
  kx_inputs_free(&in);
  return status;
}
