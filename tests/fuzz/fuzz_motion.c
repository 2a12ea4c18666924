/* libFuzzer target: what the daemon's job does with an export request, minus the disk.
 *
 * Input: one KXP1 frame. The prefix's header_len says where the header ends (cut to the
 * input); the payload is every byte after the header (payload_len is not looked at, so a
 * mutation of the payload keeps the frame usable). A request kx_request_parse accepts goes
 * through what daemon/engine/job/job.c runs before and while writing: the parser's format rows, the naming
 * (kx_name_clean_stem, kx_name_output, kx_name_check_unique; no files), then for each
 * sample kx_request_motion and every format's exporter into a kx_mem_sink. Oracles:
 * every error becomes a reply that must decode as UTF-8 JSON, and none is `internal`; an
 * exporter never fails on a motion that validated; a motion has the shape its
 * skeleton says, with finite values and rotation matrices; every NPZ written reads back with
 * the client's reader (CRCs checked) with the expected arrays and shapes and only finite
 * floats; CSV has one line per frame; BVH and CSV text holds no nan/inf. */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "export/formats.h"
#include "fuzz_util.h"
#include "job/job.h"
#include "kxp.h"
#include "request.h"
#include "motion/motion.h"
#include "import/npz_read.h"
#include "job/naming.h"
#include "motion/rotation.h"
#include "export/sink.h"

/* Samples exported per input: the payload already bounds the work, this keeps one input
 * from taking seconds when its arrays are tiny and B large. */
#define FUZZ_MAX_SAMPLES 4

static void check_floats(const float *v, size_t n) {
  FUZZ_CHECK(v != NULL);
  for (size_t i = 0; i < n; i++) FUZZ_CHECK(isfinite(v[i]));
}

static void check_rotations(const float *r, size_t n) {
  for (size_t i = 0; i < n; i++) {
    double m[9], eo, ed;
    kx_mat3_from_f32(r + i * 9, m);
    kx_mat3_rotation_error(m, &eo, &ed);
    /* derived matrices are products of checked ones (each within 1e-3), so errors add up
     * along a chain; 0.1 still tells a rotation from garbage */
    FUZZ_CHECK(eo < 0.1 && ed < 0.1);
  }
}

static void check_motion(const kx_request *req, const kx_motion *m, int sample) {
  FUZZ_CHECK(m->skel != NULL);
  FUZZ_CHECK(m->J == m->skel->num_joints);
  FUZZ_CHECK(m->T == (int)req->T && m->sample == sample);
  FUZZ_CHECK(m->input_skeleton == req->skeleton);
  if (req->skeleton == KX_SKEL_SOMA30)
    FUZZ_CHECK(m->skel->id == KX_SKEL_SOMA77);
  else
    FUZZ_CHECK(m->skel->id == req->skeleton);
  size_t T = (size_t)m->T, J = (size_t)m->J;
  check_floats(m->local_rot_mats, T * J * 9);
  check_floats(m->global_rot_mats, T * J * 9);
  check_floats(m->posed_joints, T * J * 3);
  check_floats(m->root_positions, T * 3);
  check_rotations(m->local_rot_mats, T * J);
  check_rotations(m->global_rot_mats, T * J);
  if (m->foot_contacts != NULL)
    for (size_t i = 0; i < T * (size_t)kx_motion_contacts_width(m); i++)
      FUZZ_CHECK(m->foot_contacts[i] <= 1);
  FUZZ_CHECK((m->foot_contacts != NULL) == (kx_request_array(req, "foot_contacts") != NULL));
  if (m->smooth_root_pos != NULL)
    check_floats(m->smooth_root_pos, T * 3);
  if (m->global_root_heading != NULL)
    check_floats(m->global_root_heading, T * 2);
  FUZZ_CHECK(m->n_extras >= 0 && m->n_extras <= req->n_arrays);
  for (int i = 0; i < m->n_extras; i++) {
    const kx_extra_array *e = &m->extras[i];
    FUZZ_CHECK(kx_known_array_find(e->name) == NULL && kx_request_array(req, e->name) != NULL);
    FUZZ_CHECK(e->dtype != KX_DT_F8 && e->data != NULL);
    uint64_t n = kx_dtype_size(e->dtype);
    for (int a = 0; a < e->ndim; a++) n *= e->shape[a];
    FUZZ_CHECK(n == e->nbytes);
    if (e->dtype == KX_DT_F4)
      check_floats(e->data, e->nbytes / 4);
    else
      for (size_t k = 0; k < e->nbytes; k++) FUZZ_CHECK(((const uint8_t *)e->data)[k] <= 1);
  }
}

static void check_npz_array(const kx_npz *z, const char *name, uint64_t d0, uint64_t d1,
                            uint64_t d2, uint64_t d3, int ndim) {
  const kx_npz_array *a = kx_npz_get(z, name);
  FUZZ_CHECK(a != NULL && a->ndim == ndim);
  const uint64_t want[4] = {d0, d1, d2, d3};
  for (int i = 0; i < ndim; i++) FUZZ_CHECK(a->shape[i] == want[i]);
}

static size_t count_lines(const uint8_t *p, size_t n) {
  size_t k = 0;
  for (size_t i = 0; i < n; i++) k += p[i] == '\n';
  return k;
}

/* Text output holds no "nan"/"inf" number: every value written comes from a validated
 * motion. Only a word on its own counts (joint names are letters too). */
static void check_text_finite(const uint8_t *p, size_t n) {
  for (size_t i = 0; i + 3 <= n; i++) {
    if (i > 0 && p[i - 1] != ' ' && p[i - 1] != ',' && p[i - 1] != '-' && p[i - 1] != '\n')
      continue;
    uint8_t c = p[i] | 0x20;
    if ((c == 'n' && (p[i + 1] | 0x20) == 'a' && (p[i + 2] | 0x20) == 'n') ||
        (c == 'i' && (p[i + 1] | 0x20) == 'n' && (p[i + 2] | 0x20) == 'f'))
      FUZZ_CHECK(!"nan or inf in a text export");
  }
}

/* Every float of every member is finite. */
static void check_npz_finite(const kx_npz *z) {
  for (int i = 0; i < z->n; i++) {
    const kx_npz_array *a = &z->arrays[i];
    if (strcmp(a->descr, "<f4") == 0) {
      for (size_t k = 0; k < a->nbytes / 4; k++) {
        float v;
        memcpy(&v, (const uint8_t *)a->data + 4 * k, 4);
        FUZZ_CHECK(isfinite(v));
      }
    } else if (strcmp(a->descr, "<f8") == 0) {
      for (size_t k = 0; k < a->nbytes / 8; k++) {
        double v;
        memcpy(&v, (const uint8_t *)a->data + 8 * k, 8);
        FUZZ_CHECK(isfinite(v));
      }
    }
  }
}

static void check_output(const kx_format_desc *fmt, const kx_motion *m, const kx_option_set *opts,
                         const kx_mem_sink *ms) {
  FUZZ_CHECK(ms->base.bytes == ms->len && ms->len > 0);
  uint64_t T = (uint64_t)m->T, J = (uint64_t)m->J;
  if (strcmp(fmt->name, "tracker") == 0) { /* on its own time grid: T' frames, 29 + 30 */
    kx_npz z;
    kx_error err;
    FUZZ_CHECK(kx_npz_read_mem(ms->data, ms->len, &z, &err) == 0);
    check_npz_finite(&z);
    const kx_npz_array *jp = kx_npz_get(&z, "joint_pos"), *bq = kx_npz_get(&z, "body_quat_w");
    FUZZ_CHECK(z.n == 9 && jp && bq && jp->ndim == 2 && jp->shape[1] == 29 && jp->shape[0] >= 1);
    check_npz_array(&z, "body_quat_w", jp->shape[0], 30, 4, 0, 3);
    kx_npz_free(&z);
  } else if (strcmp(fmt->name, "npz") == 0 || strcmp(fmt->name, "amass") == 0) {
    kx_npz z;
    kx_error err;
    int rc = kx_npz_read_mem(ms->data, ms->len, &z, &err);
    if (rc != 0)
      fprintf(stderr, "%s: %s\n", fmt->name, err.message);
    FUZZ_CHECK(rc == 0);
    check_npz_finite(&z);
    if (strcmp(fmt->name, "npz") == 0) {
      check_npz_array(&z, "local_rot_mats", T, J, 3, 3, 4);
      check_npz_array(&z, "global_rot_mats", T, J, 3, 3, 4);
      check_npz_array(&z, "posed_joints", T, J, 3, 0, 3);
      check_npz_array(&z, "root_positions", T, 3, 0, 0, 2);
      FUZZ_CHECK((kx_npz_get(&z, "foot_contacts") != NULL) == (m->foot_contacts != NULL));
      FUZZ_CHECK(z.n == 4 + (m->foot_contacts != NULL) + (m->smooth_root_pos != NULL) +
                            (m->global_root_heading != NULL) + m->n_extras);
    } else {
      check_npz_array(&z, "trans", T, 3, 0, 0, 2);
      check_npz_array(&z, "root_orient", T, 3, 0, 0, 2);
    }
    kx_npz_free(&z);
  } else if (strcmp(fmt->name, "csv") == 0) {
    check_text_finite(ms->data, ms->len);
    FUZZ_CHECK(ms->data[ms->len - 1] == '\n');
    FUZZ_CHECK(count_lines(ms->data, ms->len) == T + (kx_options_bool(opts, "csv_header") ? 1 : 0));
  } else if (strcmp(fmt->name, "bvh") == 0) {
    FUZZ_CHECK(ms->len > 9 && memcmp(ms->data, "HIERARCHY", 9) == 0);
    check_text_finite(ms->data, ms->len);
    FUZZ_CHECK(ms->data[ms->len - 1] == '\n');
  }
}

static void run_export(const kx_request *req, const uint8_t *payload) {
  const kx_format_desc *const *fmts = req->formats; /* resolved by the parser */
  const int nf = req->n_formats;
  kx_error err;
  kx_error_clear(&err);
  FUZZ_CHECK(nf >= 1 && nf <= KX_MAX_FORMATS);

  char clean[KX_STEM_MAX], base[KX_STEM_MAX];
  if (kx_name_clean_stem(req->output, clean, sizeof clean, base, sizeof base, &err) < 0) {
    fuzz_error_reply(req, &err);
  } else {
    int B = req->B < FUZZ_MAX_SAMPLES ? (int)req->B : FUZZ_MAX_SAMPLES;
    static char paths[FUZZ_MAX_SAMPLES * KX_MAX_FORMATS][KX_PATH_MAX];
    const char *ptrs[FUZZ_MAX_SAMPLES * KX_MAX_FORMATS];
    int n = 0, ok = 1;
    for (int s = 0; s < B && ok; s++)
      for (int f = 0; f < nf && ok; f++) {
        if (kx_name_output(clean, base, (int)req->B, s, fmts[f], paths[n], KX_PATH_MAX, &err) < 0) {
          fuzz_error_reply(req, &err);
          ok = 0;
        } else {
          ptrs[n] = paths[n];
          n++;
        }
      }
    if (ok && kx_name_check_unique(ptrs, n, &err) < 0)
      fuzz_error_reply(req, &err);
  }

  int B = req->B < FUZZ_MAX_SAMPLES ? (int)req->B : FUZZ_MAX_SAMPLES;
  for (int s = 0; s < B; s++) {
    kx_motion m;
    kx_error_clear(&err);
    if (kx_request_motion(req, payload, s, &m, &err) < 0) {
      fuzz_error_reply(req, &err);
      /* internal is for bugs and out of memory: a parsed request must not reach it */
      FUZZ_CHECK(err.code != KX_E_INTERNAL);
      return; /* the job stops at the first bad sample */
    }
    check_motion(req, &m, s);
    for (int f = 0; f < nf; f++) {
      kx_mem_sink ms;
      kx_mem_sink_init(&ms);
      kx_error_clear(&err);
      /* a motion that validated is exported: into memory, nothing can fail */
      if (fmts[f]->export_fn(&m, &req->options, &ms.base, &err) != 0) {
        fprintf(stderr, "%s: %s: %s\n", fmts[f]->name, kx_code_name(err.code), err.message);
        FUZZ_CHECK(!"export failed on a valid motion");
      }
      check_output(fmts[f], &m, &req->options, &ms);
      kx_mem_sink_release(&ms);
    }
    kx_motion_free(&m);
  }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  if (size < KXP_PREFIX_LEN)
    return 0;
  uint64_t hlen = (uint64_t)data[4] | (uint64_t)data[5] << 8 | (uint64_t)data[6] << 16 |
                  (uint64_t)data[7] << 24;
  size_t avail = size - KXP_PREFIX_LEN;
  if (hlen > avail)
    hlen = avail;
  /* exact-size copies, so a read past either end is an ASan report */
  char *header = malloc((size_t)hlen + 1);
  FUZZ_CHECK(header != NULL);
  memcpy(header, data + KXP_PREFIX_LEN, (size_t)hlen);
  header[hlen] = '\0';
  size_t plen = avail - (size_t)hlen;
  uint8_t *payload = plen ? malloc(plen) : NULL;
  FUZZ_CHECK(plen == 0 || payload != NULL);
  if (plen)
    memcpy(payload, data + KXP_PREFIX_LEN + hlen, plen);

  static kx_request req;
  kx_error err;
  kx_error_clear(&err);
  if (kx_request_parse(header, (size_t)hlen, plen, &req, &err) < 0) {
    fuzz_error_reply(&req, &err);
    FUZZ_CHECK(err.code != KX_E_INTERNAL);
  } else if (req.op == KX_OP_EXPORT)
    run_export(&req, payload);
  free(header);
  free(payload);
  return 0;
}
