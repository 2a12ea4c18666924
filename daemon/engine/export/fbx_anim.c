/* The FBX animation: one AnimationStack and AnimationLayer; per joint an AnimationCurveNode
 * "R" on Lcl Rotation with curves d|X d|Y d|Z (Euler X-Y-Z in degrees, FBX's default order
 * eEulerXYZ: R = Rz·Ry·Rx, continuous from frame to frame), and the root's "T" on Lcl
 * Translation (centimetres). A key per frame, linear, at t / fps seconds in KTime. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "export/fbx_doc.h"
#include "motion/rotation.h"

#define KEY_ATTR_LINEAR 0x4 /* FbxAnimCurveDef::eInterpolationLinear */
#define KEY_VERSION 4008

int64_t kx_fbx_ktime(int t, double fps) {
  const double per = (double)KX_FBX_TICKS_PER_SECOND / fps;
  if (per == floor(per) && per < 9e15)
    return (int64_t)t * (int64_t)per;
  return (int64_t)llroundl((long double)t * (long double)KX_FBX_TICKS_PER_SECOND / fps);
}

static void props_stack(kx_fbx_w *w, int64_t stop) {
  kx_fbx_begin(w, "Properties70", 0);
  kx_fbx_p_time(w, "LocalStart", 0);
  kx_fbx_p_time(w, "LocalStop", stop);
  kx_fbx_p_time(w, "ReferenceStart", 0);
  kx_fbx_p_time(w, "ReferenceStop", stop);
  kx_fbx_end(w);
}

static void curve_node(kx_fbx_w *w, int64_t id, const char *name, const double v0[3]) {
  static const char *const axes[3] = {"d|X", "d|Y", "d|Z"};
  kx_fbx_begin(w, "AnimationCurveNode", 0);
  kx_fbx_i64(w, id);
  kx_fbx_name_class(w, name, "AnimCurveNode");
  kx_fbx_str(w, "");
  kx_fbx_begin(w, "Properties70", 0);
  for (int k = 0; k < 3; k++) kx_fbx_p_double(w, axes[k], "Number", "", "A", v0[k]);
  kx_fbx_end(w);
  kx_fbx_end(w);
}

/* One curve; *times_at / *times_n locate the encoded KeyTime property to repeat (0: write
 * it and set them). */
static void curve(kx_fbx_w *w, int64_t id, const float *v, int T, const int64_t *ktimes,
                  size_t *times_at, size_t *times_n) {
  static const float attr_data[4] = {0.0f, 0.0f, 9.419963346924634e-30f, 0.0f};
  const int32_t flags = KEY_ATTR_LINEAR, refcount = T;
  kx_fbx_begin(w, "AnimationCurve", 0);
  kx_fbx_i64(w, id);
  kx_fbx_name_class(w, "", "AnimCurve");
  kx_fbx_str(w, "");
  kx_fbx_node_f64(w, "Default", (double)v[0]);
  kx_fbx_node_i32(w, "KeyVer", KEY_VERSION);
  kx_fbx_begin(w, "KeyTime", 0);
  if (*times_n) {
    kx_fbx_repeat(w, *times_at, *times_n);
  } else {
    *times_at = w->len;
    kx_fbx_array(w, 'l', ktimes, (uint32_t)T, 8);
    *times_n = w->len - *times_at;
  }
  kx_fbx_end(w);
  /* a curve that moves is float32 noise to deflate (it comes out no shorter): stored; a
   * still one (SOMA's relaxed hands) deflates to a few bytes */
  int still = 1;
  for (int t = 1; t < T && still; t++) still = v[t] == v[0];
  kx_fbx_begin(w, "KeyValueFloat", 0);
  kx_fbx_array_as(w, 'f', v, (uint32_t)T, 4, still);
  kx_fbx_end(w);
  kx_fbx_begin(w, "KeyAttrFlags", 0);
  kx_fbx_array(w, 'i', &flags, 1, 4);
  kx_fbx_end(w);
  kx_fbx_begin(w, "KeyAttrDataFloat", 0);
  kx_fbx_array(w, 'f', attr_data, 4, 4);
  kx_fbx_end(w);
  kx_fbx_begin(w, "KeyAttrRefCount", 0);
  kx_fbx_array(w, 'i', &refcount, 1, 4);
  kx_fbx_end(w);
  kx_fbx_end(w);
}

/* Joint j's Euler angles over the clip into xyz[3][T] (degrees, continuous). */
static void joint_angles(const kx_motion *m, int j, double *mats, double *zyx, float *xyz) {
  const int T = m->T, J = m->J;
  for (int t = 0; t < T; t++)
    kx_mat3_from_f32(m->local_rot_mats + ((size_t)t * J + j) * 9, mats + (size_t)t * 9);
  kx_mat3_to_euler_zyx_deg_n(mats, T, zyx);
  double prev[3] = {zyx[0], zyx[1], zyx[2]}, v[3];
  for (int t = 0; t < T; t++) {
    kx_euler_zyx_deg_nearest(zyx + (size_t)t * 3, prev, v);
    xyz[t] = (float)v[2];
    xyz[(size_t)T + t] = (float)v[1];
    xyz[2 * (size_t)T + t] = (float)v[0];
  }
}

int kx_fbx_write_animation(kx_fbx_w *w, const kx_motion *m) {
  const int T = m->T, J = m->J;
  const int64_t stop = kx_fbx_ktime(T - 1, m->fps);
  kx_fbx_begin(w, "AnimationStack", 1);
  kx_fbx_i64(w, FBX_ID_STACK);
  kx_fbx_name_class(w, "motion", "AnimStack");
  kx_fbx_str(w, "");
  props_stack(w, stop);
  kx_fbx_end(w);
  kx_fbx_begin(w, "AnimationLayer", 1);
  kx_fbx_i64(w, FBX_ID_LAYER);
  kx_fbx_name_class(w, "BaseLayer", "AnimLayer");
  kx_fbx_str(w, "");
  kx_fbx_end(w);

  int64_t *ktimes = malloc((size_t)T * sizeof *ktimes);
  double *mats = malloc((size_t)T * 9 * sizeof *mats);
  double *zyx = malloc((size_t)T * 3 * sizeof *zyx);
  float *xyz = malloc((size_t)T * 3 * sizeof *xyz);
  if (!ktimes || !mats || !zyx || !xyz) {
    free(ktimes), free(mats), free(zyx), free(xyz);
    w->failed = 1;
    return -1;
  }
  for (int t = 0; t < T; t++) ktimes[t] = kx_fbx_ktime(t, m->fps);
  size_t times_at = 0, times_n = 0;
  for (int j = 0; j < J && !w->failed; j++) {
    joint_angles(m, j, mats, zyx, xyz);
    const double v0[3] = {xyz[0], xyz[T], xyz[2 * (size_t)T]};
    curve_node(w, FBX_ID_R_NODE(j), "R", v0);
    for (int k = 0; k < 3; k++)
      curve(w, FBX_ID_R_CURVE(j, k), xyz + (size_t)k * T, T, ktimes, &times_at, &times_n);
  }
  for (int k = 0; k < 3; k++)
    for (int t = 0; t < T; t++)
      xyz[(size_t)k * T + t] = (float)(m->root_positions[(size_t)t * 3 + k] * KX_FBX_CM_PER_M);
  const double t0[3] = {xyz[0], xyz[T], xyz[2 * (size_t)T]};
  curve_node(w, FBX_ID_ROOT_T_NODE, "T", t0);
  for (int k = 0; k < 3; k++)
    curve(w, FBX_ID_ROOT_T_CURVE + k, xyz + (size_t)k * T, T, ktimes, &times_at, &times_n);
  free(ktimes), free(mats), free(zyx), free(xyz);
  return w->failed ? -1 : 0;
}

void kx_fbx_connect_animation(kx_fbx_w *w, const kx_motion *m) {
  static const char *const axes[3] = {"d|X", "d|Y", "d|Z"};
  kx_fbx_connect(w, FBX_ID_LAYER, FBX_ID_STACK, NULL);
  for (int j = 0; j < m->J; j++) {
    kx_fbx_connect(w, FBX_ID_R_NODE(j), FBX_ID_LAYER, NULL);
    kx_fbx_connect(w, FBX_ID_R_NODE(j), FBX_ID_MODEL(j), "Lcl Rotation");
    for (int k = 0; k < 3; k++) kx_fbx_connect(w, FBX_ID_R_CURVE(j, k), FBX_ID_R_NODE(j), axes[k]);
  }
  kx_fbx_connect(w, FBX_ID_ROOT_T_NODE, FBX_ID_LAYER, NULL);
  kx_fbx_connect(w, FBX_ID_ROOT_T_NODE, FBX_ID_MODEL(0), "Lcl Translation");
  for (int k = 0; k < 3; k++)
    kx_fbx_connect(w, FBX_ID_ROOT_T_CURVE + k, FBX_ID_ROOT_T_NODE, axes[k]);
}
