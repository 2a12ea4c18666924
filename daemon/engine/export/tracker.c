/* The tracker NPZ: the motion.npz of mjlab's tracking task (its csv_to_npz.py), written
 * without a simulator. The source frames' qpos rows are the G1 CSV's (kx_qpos_row under
 * g1_projection, rounded to float32 as the file holds them); they are resampled to
 * tracker_fps and differentiated as mjlab's MotionLoader does (motion/g1_track.h), and every
 * output frame's body poses and velocities come from the G1's forward kinematics
 * (motion/g1_body.h), what mj_forward reports for that qpos and qvel.
 *
 * Keys, in mjlab's order: fps <f8 [1]; joint_pos, joint_vel <f4 [T,29]; body_pos_w <f4
 * [T,30,3]; body_quat_w <f4 [T,30,4] (w x y z); body_lin_vel_w, body_ang_vel_w <f4
 * [T,30,3]; then joint_names [29] and body_names [30], numpy unicode (<U) arrays. */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if defined(__SSE2__)
#include <emmintrin.h>
#define KX_TRACKER_SSE2 1
#endif

#include "export/formats.h"
#include "export/npz_writer.h"
#include "export/qpos_csv.h"
#include "export/tracker.h"
#include "motion/g1_track.h"
#include "motion/resample.h"

#define NAME_UNITS 32 /* the longest name, right_shoulder_pitch_joint, has 26 */

/* The output arrays, one allocation. */
typedef struct tracker_bufs {
  double *src, *qpos, *qvel;
  float *joint_pos, *joint_vel, *body_pos, *body_quat, *body_lin, *body_ang;
  unsigned char *used; /* per source frame: read by the resampling */
} tracker_bufs;

static void *carve(char **p, size_t bytes) {
  void *r = *p;
  *p += bytes;
  return r;
}

static void *bufs_alloc(tracker_bufs *b, size_t n, size_t T) {
  const size_t bytes = n * KX_TRACKER_SOURCE_BYTES + T * KX_TRACKER_FRAME_BYTES;
  char *block = malloc(bytes ? bytes : 1), *p = block;
  if (block == NULL)
    return NULL;
  b->src = carve(&p, n * KX_G1_QPOS * 8);
  b->qpos = carve(&p, T * KX_G1_QPOS * 8);
  b->qvel = carve(&p, T * KX_G1_QVEL * 8);
  b->joint_pos = carve(&p, T * KX_G1_HINGES * 4);
  b->joint_vel = carve(&p, T * KX_G1_HINGES * 4);
  b->body_pos = carve(&p, T * KX_G1_BODIES * 3 * 4);
  b->body_quat = carve(&p, T * KX_G1_BODIES * 4 * 4);
  b->body_lin = carve(&p, T * KX_G1_BODIES * 3 * 4);
  b->body_ang = carve(&p, T * KX_G1_BODIES * 3 * 4);
  b->used = carve(&p, n);
  return block;
}

/* A velocity as float32: a root that jumps by ~1e38 m a frame (finite float32 positions,
 * validated) would overflow it; such a value is written as ±FLT_MAX, so that every member
 * stays finite. */
static float vel32(double v) { return v > FLT_MAX ? FLT_MAX : v < -FLT_MAX ? -FLT_MAX : (float)v; }

/* vel32 of n values, two at a time on SSE2: minpd(FLT_MAX, v) is FLT_MAX < v ? FLT_MAX : v and
 * maxpd(-FLT_MAX, t) is -FLT_MAX > t ? -FLT_MAX : t (a NaN passes through both, as in vel32),
 * then cvtpd2ps rounds as the cast does: the same floats */
static void vel32_n(const double *v, float *out, int n) {
  int i = 0;
#ifdef KX_TRACKER_SSE2
  const __m128d hi = _mm_set1_pd(FLT_MAX), lo = _mm_set1_pd(-FLT_MAX);
  for (; i + 2 <= n; i += 2) {
    const __m128d t = _mm_max_pd(lo, _mm_min_pd(hi, _mm_loadu_pd(v + i)));
    _mm_storel_pi((__m64 *)(void *)(out + i), _mm_cvtpd_ps(t));
  }
#endif
  for (; i < n; i++) out[i] = vel32(v[i]);
}

/* Output frame t's arrays from its resampled qpos and qvel. */
static void frame_out(const tracker_bufs *b, size_t t) {
  const double *q = b->qpos + t * KX_G1_QPOS, *v = b->qvel + t * KX_G1_QVEL;
  kx_g1_pose pose;
  double lin[KX_G1_BODIES][3], ang[KX_G1_BODIES][3];
  kx_g1_forward(q, &pose);
  kx_g1_velocity(&pose, v, lin, ang);
  for (int j = 0; j < KX_G1_HINGES; j++) b->joint_pos[t * KX_G1_HINGES + j] = (float)q[7 + j];
  vel32_n(v + 6, b->joint_vel + t * KX_G1_HINGES, KX_G1_HINGES);
  /* flat loops over the [30][3] and [30][4] arrays, which the compiler vectorises */
  float *bp = b->body_pos + t * KX_G1_BODIES * 3, *bq = b->body_quat + t * KX_G1_BODIES * 4;
  float *bl = b->body_lin + t * KX_G1_BODIES * 3, *ba = b->body_ang + t * KX_G1_BODIES * 3;
  const double *pq = &pose.quat[0][0], *pp = &pose.pos[0][0];
  for (int i = 0; i < KX_G1_BODIES * 4; i++) bq[i] = (float)pq[i];
  for (int i = 0; i < KX_G1_BODIES * 3; i++) bp[i] = (float)pp[i];
  vel32_n(&lin[0][0], bl, KX_G1_BODIES * 3);
  vel32_n(&ang[0][0], ba, KX_G1_BODIES * 3);
}

/* n names as a numpy <U array of `units` code units each (ASCII). */
static void names_utf32(const char *const *names, int n, int units, uint32_t *out) {
  for (int i = 0; i < n; i++) {
    const char *s = names[i];
    for (int k = 0; k < units; k++) out[i * units + k] = (uint32_t)(unsigned char)(*s ? *s++ : 0);
  }
}

static int longest(const char *const *names, int n) {
  size_t m = 1;
  for (int i = 0; i < n; i++) m = strlen(names[i]) > m ? strlen(names[i]) : m;
  return (int)m;
}

static int write_npz(const tracker_bufs *b, uint64_t T, double fps, int compress, kx_sink *sink,
                     kx_error *err) {
  const kx_g1_body *body = kx_g1_body_table();
  const char *jn[KX_G1_HINGES], *bn[KX_G1_BODIES];
  for (int i = 0; i < KX_G1_BODIES; i++) {
    bn[i] = body[i].name;
    if (i > 0)
      jn[i - 1] = body[i].joint;
  }
  uint32_t jtext[KX_G1_HINGES * NAME_UNITS], btext[KX_G1_BODIES * NAME_UNITS];
  const int ju = longest(jn, KX_G1_HINGES), bu = longest(bn, KX_G1_BODIES);
  names_utf32(jn, KX_G1_HINGES, ju, jtext);
  names_utf32(bn, KX_G1_BODIES, bu, btext);
  char jdescr[16], bdescr[16];
  snprintf(jdescr, sizeof jdescr, "<U%d", ju);
  snprintf(bdescr, sizeof bdescr, "<U%d", bu);
  const uint64_t one = 1, nj = KX_G1_HINGES, nb = KX_G1_BODIES;
  const uint64_t sj[2] = {T, KX_G1_HINGES}, s3[3] = {T, KX_G1_BODIES, 3},
                 s4[3] = {T, KX_G1_BODIES, 4};
  const size_t bj = T * KX_G1_HINGES * 4, b3 = T * KX_G1_BODIES * 3 * 4, b4 = T * KX_G1_BODIES * 16;
  kx_npz_writer w;
  memset(&w, 0, sizeof w);
  int rc = -1;
  if (kx_npz_begin(&w, sink, compress, err) == 0 &&
      kx_npz_add(&w, "fps", "<f8", 1, &one, &fps, 8, err) == 0 &&
      kx_npz_add(&w, "joint_pos", "<f4", 2, sj, b->joint_pos, bj, err) == 0 &&
      kx_npz_add(&w, "joint_vel", "<f4", 2, sj, b->joint_vel, bj, err) == 0 &&
      kx_npz_add(&w, "body_pos_w", "<f4", 3, s3, b->body_pos, b3, err) == 0 &&
      kx_npz_add(&w, "body_quat_w", "<f4", 3, s4, b->body_quat, b4, err) == 0 &&
      kx_npz_add(&w, "body_lin_vel_w", "<f4", 3, s3, b->body_lin, b3, err) == 0 &&
      kx_npz_add(&w, "body_ang_vel_w", "<f4", 3, s3, b->body_ang, b3, err) == 0 &&
      kx_npz_add(&w, "joint_names", jdescr, 1, &nj, jtext, (size_t)ju * 4 * KX_G1_HINGES, err) ==
          0 &&
      kx_npz_add(&w, "body_names", bdescr, 1, &nb, btext, (size_t)bu * 4 * KX_G1_BODIES, err) ==
          0 &&
      kx_npz_end(&w, err) == 0)
    rc = 0;
  kx_npz_release(&w);
  return rc;
}

int kx_export_tracker(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err) {
  if (m->skel == NULL || m->skel->id != KX_SKEL_G1SKEL34)
    return kx_fail(err, KX_E_UNSUPPORTED_FORMAT,
                   "formats: 'tracker' needs skeleton g1skel34, not %s",
                   m->skel ? m->skel->name : "(none)");
  const double fps = kx_options_rate(o, "tracker_fps");
  /* the memory the format table reserves covers this many output frames per source frame */
  if (fps > KX_RESAMPLE_MAX_RATIO * m->fps)
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "tracker_fps: %g Hz is more than %d times the motion's %g Hz", fps,
                   KX_RESAMPLE_MAX_RATIO, m->fps);
  const double Td = kx_track_frames(m->T, m->fps, fps);
  if (!(Td >= 1 && Td <= KX_RESAMPLE_MAX_FRAMES))
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "tracker_fps: %g Hz from %g Hz gives %.0f frames, at most %d", fps, m->fps, Td,
                   KX_RESAMPLE_MAX_FRAMES);
  const size_t n = (size_t)m->T, T = (size_t)Td;
  tracker_bufs b;
  void *block = bufs_alloc(&b, n, T);
  if (block == NULL)
    return kx_fail(err, KX_E_INTERNAL, "tracker: out of memory for %zu frames", T);
  const kx_g1_frames *g1 = kx_g1_frames_get();
  const kx_g1_rule rule = kx_qpos_csv_rule(o);
  if (m->angles_only && (m->hinge_angles == NULL || m->hinge_rule != (int)rule)) {
    free(block); /* only the reader's angles stand for the hinges of such a motion */
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "g1_projection: the motion was read for the tracker under another rule");
  }
  /* only the source rows the grid reads (a 120 fps source at 50 Hz skips one in six) */
  kx_track_sources(m->T, m->fps, fps, (int)T, b.used);
  for (size_t t = 0; t < n; t++) {
    double *row = b.src + t * KX_G1_QPOS;
    if (!b.used[t])
      continue;
    kx_qpos_row(m, (int)t, g1, rule, row);
    for (int c = 0; c < KX_G1_QPOS; c++) row[c] = (double)(float)row[c]; /* the CSV's values */
  }
  kx_track_resample(b.src, m->T, m->fps, fps, b.qpos, (int)T);
  kx_track_velocity(b.qpos, (int)T, fps, b.qvel);
  for (size_t t = 0; t < T; t++) frame_out(&b, t);
  const int rc = write_npz(&b, T, fps, kx_options_bool(o, "compress"), sink, err);
  free(block);
  return rc;
}
