/* Shared by the BVH exporter's tests: a small BVH reader of our own (hierarchy, channels,
 * frames, its forward kinematics) and the exporter's text for a motion. */
#ifndef KX_TEST_BVHTEST_H
#define KX_TEST_BVHTEST_H

#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "export/formats.h"
#include "export/sink.h"
#include "motion/rotation.h"

#define BVH_MAX_JOINTS 96

typedef struct bvh_doc {
  int n; /* joints including the Root wrapper, in file order */
  char name[BVH_MAX_JOINTS][64];
  int parent[BVH_MAX_JOINTS];
  double offset[BVH_MAX_JOINTS][3];
  int nch[BVH_MAX_JOINTS];
  char ch[BVH_MAX_JOINTS][6][12];
  int first_value[BVH_MAX_JOINTS]; /* index of the joint's first channel in a frame row */
  int frames;
  char frame_time[64];
  int per_frame;
  double *values;       /* [frames][per_frame] */
  size_t hierarchy_len; /* bytes up to and including "MOTION\n" */
} bvh_doc;

static inline char *next_tok(char **p) {
  char *s = *p;
  while (*s == ' ' || *s == '\t' || *s == '\n' || *s == '\r') s++;
  if (!*s)
    return NULL;
  char *e = s;
  while (*e && *e != ' ' && *e != '\t' && *e != '\n' && *e != '\r') e++;
  if (*e)
    *e++ = '\0';
  *p = e;
  return s;
}

/* Parses the text (modified in place); fails the test on a syntax error. */
static inline void bvh_parse(char *text, bvh_doc *d) {
  memset(d, 0, sizeof *d);
  char *mot = strstr(text, "\nMOTION\n");
  assert_non_null(mot);
  d->hierarchy_len = (size_t)(mot - text) + 8;
  char *p = text;
  int stack[BVH_MAX_JOINTS], depth = 0, cur = -1, nvals = 0;
  char *t = next_tok(&p);
  assert_string_equal(t, "HIERARCHY");
  while ((t = next_tok(&p)) && strcmp(t, "MOTION") != 0) {
    if (!strcmp(t, "ROOT") || !strcmp(t, "JOINT")) {
      assert_true(d->n < BVH_MAX_JOINTS);
      cur = d->n++;
      snprintf(d->name[cur], sizeof d->name[cur], "%s", next_tok(&p));
      d->parent[cur] = depth ? stack[depth - 1] : -1;
    } else if (!strcmp(t, "{")) {
      stack[depth++] = cur;
    } else if (!strcmp(t, "}")) {
      assert_true(depth > 0);
      depth--;
    } else if (!strcmp(t, "OFFSET")) {
      for (int k = 0; k < 3; k++) d->offset[cur][k] = strtod(next_tok(&p), NULL);
    } else if (!strcmp(t, "CHANNELS")) {
      d->nch[cur] = atoi(next_tok(&p));
      assert_in_range(d->nch[cur], 0, 6);
      d->first_value[cur] = nvals;
      nvals += d->nch[cur];
      for (int k = 0; k < d->nch[cur]; k++)
        snprintf(d->ch[cur][k], sizeof d->ch[cur][k], "%s", next_tok(&p));
    } else {
      fail_msg("unexpected token \"%s\" in the hierarchy", t);
    }
  }
  assert_non_null(t);
  assert_int_equal(depth, 0);
  assert_string_equal(next_tok(&p), "Frames:");
  d->frames = atoi(next_tok(&p));
  assert_string_equal(next_tok(&p), "Frame");
  assert_string_equal(next_tok(&p), "Time:");
  snprintf(d->frame_time, sizeof d->frame_time, "%s", next_tok(&p));
  d->per_frame = nvals;
  d->values = malloc(sizeof(double) * (size_t)nvals * (size_t)(d->frames > 0 ? d->frames : 1));
  assert_non_null(d->values);
  for (int i = 0; i < nvals * d->frames; i++) {
    t = next_tok(&p);
    if (!t)
      fail_msg("motion data ends after %d of %d values", i, nvals * d->frames);
    char *end;
    d->values[i] = strtod(t, &end);
    assert_true(*end == '\0' && isfinite(d->values[i]));
  }
  assert_null(next_tok(&p)); /* nothing after the last frame */
}

static inline int bvh_find(const bvh_doc *d, const char *name) {
  for (int i = 0; i < d->n; i++)
    if (!strcmp(d->name[i], name))
      return i;
  return -1;
}

/* Local rotation of joint i at frame t from its Z/Y/X channels (in file order). */
static inline void bvh_local_rot(const bvh_doc *d, int i, int t, double r[9]) {
  const double *v = d->values + (size_t)t * d->per_frame + d->first_value[i];
  double zyx[3] = {0, 0, 0};
  int nrot = 0;
  for (int k = 0; k < d->nch[i]; k++) {
    if (!strcmp(d->ch[i][k], "Zrotation"))
      zyx[0] = v[k], nrot++;
    if (!strcmp(d->ch[i][k], "Yrotation"))
      zyx[1] = v[k], nrot++;
    if (!strcmp(d->ch[i][k], "Xrotation"))
      zyx[2] = v[k], nrot++;
  }
  assert_int_equal(nrot, 3);
  kx_euler_zyx_deg_to_mat3(zyx, r);
}

/* World positions (cm) of every joint at frame t: a joint with position channels is placed
 * there in its parent's frame (replacing its OFFSET), the others at their OFFSET. */
static inline void bvh_fk(const bvh_doc *d, int t, double (*pos)[3], double (*rot)[9]) {
  for (int i = 0; i < d->n; i++) {
    const double *v = d->values + (size_t)t * d->per_frame + d->first_value[i];
    double off[3] = {d->offset[i][0], d->offset[i][1], d->offset[i][2]}, local[9];
    for (int k = 0; k < d->nch[i]; k++) {
      if (!strcmp(d->ch[i][k], "Xposition"))
        off[0] = v[k];
      if (!strcmp(d->ch[i][k], "Yposition"))
        off[1] = v[k];
      if (!strcmp(d->ch[i][k], "Zposition"))
        off[2] = v[k];
    }
    bvh_local_rot(d, i, t, local);
    int p = d->parent[i];
    if (p < 0) {
      memcpy(pos[i], off, sizeof off);
      memcpy(rot[i], local, sizeof local);
    } else {
      double w[3];
      kx_mat3_vec(rot[p], off, w);
      for (int k = 0; k < 3; k++) pos[i][k] = pos[p][k] + w[k];
      kx_mat3_mul(rot[p], local, rot[i]);
    }
  }
}

static inline char *export_text_opts(const kx_motion *m, const kx_option_set *o, size_t *len) {
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  kx_error err = {0};
  if (kx_export_bvh(m, o, &ms.base, &err) < 0)
    fail_msg("kx_export_bvh: %s: %s", kx_code_name(err.code), err.message);
  assert_int_equal(ms.base.bytes, ms.len);
  char *s = malloc(ms.len + 1);
  assert_non_null(s);
  memcpy(s, ms.data, ms.len);
  s[ms.len] = '\0';
  if (len)
    *len = ms.len;
  kx_mem_sink_release(&ms);
  return s;
}

static inline char *export_text(const kx_motion *m, size_t *len) {
  return export_text_opts(m, NULL, len);
}

#endif
