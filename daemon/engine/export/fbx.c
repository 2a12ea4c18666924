/* Binary FBX 7.4 export, every skeleton, one file per sample (records: fbx_node.c):
 *   - GlobalSettings: Y up, +Z front, +X coord (right-handed, Kimodo's axes), UnitScaleFactor
 *     1 (centimetres: every length is written ×100), the frame rate as TimeMode (a standard
 *     mode, else eCustom with CustomFrameRate), the clip as TimeSpanStart/Stop;
 *   - a Model "LimbNode" per joint with a NodeAttribute "LimbNode", named and parented as
 *     the skeleton, Lcl Translation the neutral offset from the parent (the root: its neutral
 *     position), no rest rotation; a BindPose with each joint's rest global matrix;
 *   - the animation of fbx_anim.c, and with fbx_mesh the skinned bone solids of fbx_mesh.c;
 *   - Definitions counting every object kind, Connections (OO, OP) tying them together.
 * FileId and CreationTime are fixed (the footer readers accept matches them), so the file
 * depends on the motion alone. The file is built in memory, then written to the sink. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "export/fbx_doc.h"
#include "export/formats.h"

#ifndef KX_ENGINE_VERSION
#define KX_ENGINE_VERSION "unknown"
#endif

#define FBX_TIME_MODE_CUSTOM 14

static const uint8_t fbx_file_id[16] = {0x28, 0xb3, 0x2a, 0xeb, 0xb6, 0x24, 0xcc, 0xc2,
                                        0xbf, 0xc8, 0xb0, 0x2a, 0xa9, 0x2b, 0xfc, 0xf1};
static const char fbx_creation_time[] = "1970-01-01 10:00:00:000";
static const char fbx_creator[] = "kimodo-exportd " KX_ENGINE_VERSION;

/* FbxTime::EMode of a rate, eCustom when none matches within 1e-6. */
static int time_mode(double fps) {
  static const struct {
    double fps;
    int mode;
  } modes[] = {{120.0, 1},         {100.0, 2},         {60.0, 3},         {50.0, 4},
               {48.0, 5},          {30.0, 6},          {30.0 / 1.001, 9}, {25.0, 10},
               {24.0, 11},         {24.0 / 1.001, 13}, {96.0, 15},        {72.0, 16},
               {60.0 / 1.001, 17}, {120.0 / 1.001, 18}};
  for (size_t i = 0; i < sizeof modes / sizeof modes[0]; i++)
    if (fabs(fps - modes[i].fps) < 1e-6)
      return modes[i].mode;
  return FBX_TIME_MODE_CUSTOM;
}

static void header(kx_fbx_w *w) {
  static const char *const stamp[] = {"Version", "Year",   "Month",  "Day",
                                      "Hour",    "Minute", "Second", "Millisecond"};
  static const int32_t value[] = {1000, 1970, 1, 1, 10, 0, 0, 0};
  kx_fbx_begin(w, "FBXHeaderExtension", 0);
  kx_fbx_node_i32(w, "FBXHeaderVersion", 1003);
  kx_fbx_node_i32(w, "FBXVersion", KX_FBX_VERSION);
  kx_fbx_node_i32(w, "EncryptionType", 0);
  kx_fbx_begin(w, "CreationTimeStamp", 0);
  for (int i = 0; i < 8; i++) kx_fbx_node_i32(w, stamp[i], value[i]);
  kx_fbx_end(w);
  kx_fbx_node_str(w, "Creator", fbx_creator);
  kx_fbx_end(w);
  kx_fbx_begin(w, "FileId", 0);
  kx_fbx_raw(w, fbx_file_id, sizeof fbx_file_id);
  kx_fbx_end(w);
  kx_fbx_node_str(w, "CreationTime", fbx_creation_time);
  kx_fbx_node_str(w, "Creator", fbx_creator);
}

static void global_settings(kx_fbx_w *w, const kx_motion *m) {
  static const double black[3] = {0, 0, 0};
  kx_fbx_begin(w, "GlobalSettings", 0);
  kx_fbx_node_i32(w, "Version", 1000);
  kx_fbx_begin(w, "Properties70", 0);
  kx_fbx_p_int(w, "UpAxis", "int", 1);
  kx_fbx_p_int(w, "UpAxisSign", "int", 1);
  kx_fbx_p_int(w, "FrontAxis", "int", 2);
  kx_fbx_p_int(w, "FrontAxisSign", "int", 1);
  kx_fbx_p_int(w, "CoordAxis", "int", 0);
  kx_fbx_p_int(w, "CoordAxisSign", "int", 1);
  kx_fbx_p_int(w, "OriginalUpAxis", "int", 1);
  kx_fbx_p_int(w, "OriginalUpAxisSign", "int", 1);
  kx_fbx_p_double(w, "UnitScaleFactor", "double", "Number", "", 1.0);
  kx_fbx_p_double(w, "OriginalUnitScaleFactor", "double", "Number", "", 1.0);
  kx_fbx_p_vec3(w, "AmbientColor", "ColorRGB", "Color", "", black);
  kx_fbx_p_str(w, "DefaultCamera", "Producer Perspective");
  kx_fbx_p_int(w, "TimeMode", "enum", time_mode(m->fps));
  kx_fbx_p_time(w, "TimeSpanStart", 0);
  kx_fbx_p_time(w, "TimeSpanStop", kx_fbx_ktime(m->T - 1, m->fps));
  kx_fbx_p_double(w, "CustomFrameRate", "double", "Number", "", m->fps);
  kx_fbx_end(w);
  kx_fbx_end(w);
}

static void documents(kx_fbx_w *w) {
  kx_fbx_begin(w, "Documents", 0);
  kx_fbx_node_i32(w, "Count", 1);
  kx_fbx_begin(w, "Document", 0);
  kx_fbx_i64(w, FBX_ID_DOCUMENT);
  kx_fbx_str(w, "Scene");
  kx_fbx_str(w, "Scene");
  kx_fbx_begin(w, "Properties70", 0);
  kx_fbx_p_str(w, "ActiveAnimStackName", "motion");
  kx_fbx_end(w);
  kx_fbx_node_i64(w, "RootNode", 0);
  kx_fbx_end(w);
  kx_fbx_end(w);
  kx_fbx_begin(w, "References", 0);
  kx_fbx_end(w);
}

static void object_type(kx_fbx_w *w, const char *type, int count) {
  kx_fbx_begin(w, "ObjectType", 0);
  kx_fbx_str(w, type);
  kx_fbx_node_i32(w, "Count", count);
  kx_fbx_end(w);
}

static void definitions(kx_fbx_w *w, int J, int mesh, int clusters) {
  const int counts[] = {1, J + mesh, J, 1, 1, 1, J + 1, 3 * (J + 1), mesh, mesh ? 1 + clusters : 0};
  static const char *const types[] = {
      "GlobalSettings", "Model",          "NodeAttribute",      "Pose",
      "AnimationStack", "AnimationLayer", "AnimationCurveNode", "AnimationCurve",
      "Geometry",       "Deformer"};
  int total = 0;
  for (int i = 0; i < 10; i++) total += counts[i];
  kx_fbx_begin(w, "Definitions", 0);
  kx_fbx_node_i32(w, "Version", 100);
  kx_fbx_node_i32(w, "Count", total);
  for (int i = 0; i < 10; i++)
    if (counts[i])
      object_type(w, types[i], counts[i]);
  kx_fbx_end(w);
}

static void joint(kx_fbx_w *w, const kx_skeleton *s, int j) {
  static const double zero[3] = {0, 0, 0}, one[3] = {1, 1, 1};
  kx_fbx_begin(w, "NodeAttribute", 0);
  kx_fbx_i64(w, FBX_ID_ATTR(j));
  kx_fbx_name_class(w, s->joint_names[j], "NodeAttribute");
  kx_fbx_str(w, "LimbNode");
  kx_fbx_node_str(w, "TypeFlags", "Skeleton");
  kx_fbx_end(w);

  const int p = s->parents[j];
  double t[3];
  for (int k = 0; k < 3; k++)
    t[k] = (s->neutral_joints[j][k] - (p < 0 ? 0.0 : s->neutral_joints[p][k])) * KX_FBX_CM_PER_M;
  kx_fbx_begin(w, "Model", 0);
  kx_fbx_i64(w, FBX_ID_MODEL(j));
  kx_fbx_name_class(w, s->joint_names[j], "Model");
  kx_fbx_str(w, "LimbNode");
  kx_fbx_node_i32(w, "Version", 232);
  kx_fbx_begin(w, "Properties70", 0);
  kx_fbx_p_int(w, "RotationOrder", "enum", 0); /* eEulerXYZ */
  kx_fbx_p_int(w, "InheritType", "enum", 1);   /* eInheritRSrs */
  kx_fbx_p_int(w, "DefaultAttributeIndex", "int", 0);
  kx_fbx_p_vec3(w, "Lcl Translation", "Lcl Translation", "", p < 0 ? "A+" : "A", t);
  kx_fbx_p_vec3(w, "Lcl Rotation", "Lcl Rotation", "", "A+", zero);
  kx_fbx_p_vec3(w, "Lcl Scaling", "Lcl Scaling", "", "A", one);
  kx_fbx_end(w);
  kx_fbx_node_i32(w, "MultiLayer", 0);
  kx_fbx_node_i32(w, "MultiTake", 0);
  kx_fbx_begin(w, "Shading", 0);
  kx_fbx_bool(w, 1);
  kx_fbx_end(w);
  kx_fbx_node_str(w, "Culling", "CullingOff");
  kx_fbx_end(w);
}

static void pose_node(kx_fbx_w *w, int64_t id, const double m[16]) {
  kx_fbx_begin(w, "PoseNode", 0);
  kx_fbx_node_i64(w, "Node", id);
  kx_fbx_begin(w, "Matrix", 0);
  kx_fbx_array(w, 'd', m, 16, 8);
  kx_fbx_end(w);
  kx_fbx_end(w);
}

static void bind_pose(kx_fbx_w *w, const kx_skeleton *s, int mesh) {
  static const double origin[3] = {0, 0, 0};
  double M[16];
  kx_fbx_begin(w, "Pose", 0);
  kx_fbx_i64(w, FBX_ID_POSE);
  kx_fbx_name_class(w, "BindPose", "Pose");
  kx_fbx_str(w, "BindPose");
  kx_fbx_node_str(w, "Type", "BindPose");
  kx_fbx_node_i32(w, "Version", 100);
  kx_fbx_node_i32(w, "NbPoseNodes", s->num_joints + mesh);
  if (mesh) {
    kx_fbx_translation(origin, 1.0, M);
    pose_node(w, FBX_ID_BODY_MODEL, M);
  }
  for (int j = 0; j < s->num_joints; j++) {
    kx_fbx_translation(s->neutral_joints[j], KX_FBX_CM_PER_M, M);
    pose_node(w, FBX_ID_MODEL(j), M);
  }
  kx_fbx_end(w);
}

static void takes(kx_fbx_w *w, int64_t stop) {
  kx_fbx_begin(w, "Takes", 0);
  kx_fbx_node_str(w, "Current", "motion");
  kx_fbx_begin(w, "Take", 0);
  kx_fbx_str(w, "motion");
  kx_fbx_node_str(w, "FileName", "motion.tak");
  static const char *const spans[] = {"LocalTime", "ReferenceTime"};
  for (int i = 0; i < 2; i++) {
    kx_fbx_begin(w, spans[i], 0);
    kx_fbx_i64(w, 0);
    kx_fbx_i64(w, stop);
    kx_fbx_end(w);
  }
  kx_fbx_end(w);
  kx_fbx_end(w);
}

/* Bytes to reserve: a guess from the raw sizes (deflated arrays are smaller). */
static size_t reserve_for(const kx_motion *m, const kx_glb_mesh *mesh) {
  size_t n = 65536 + (size_t)m->J * 2048 + (size_t)(m->J + 1) * 3 * ((size_t)m->T * 12 + 512);
  if (mesh)
    n += (size_t)mesh->n_verts * 40 + (size_t)mesh->n_tris * 12;
  return n;
}

static void objects(kx_fbx_w *w, const kx_motion *m, const kx_glb_mesh *mesh) {
  const kx_skeleton *s = m->skel;
  kx_fbx_begin(w, "Objects", 0);
  for (int j = 0; j < s->num_joints; j++) joint(w, s, j);
  bind_pose(w, s, mesh != NULL);
  if (mesh)
    kx_fbx_write_mesh(w, s, mesh);
  kx_fbx_write_animation(w, m);
  kx_fbx_end(w);
}

static void connections(kx_fbx_w *w, const kx_motion *m, const kx_glb_mesh *mesh) {
  const kx_skeleton *s = m->skel;
  kx_fbx_begin(w, "Connections", 0);
  for (int j = 0; j < s->num_joints; j++) {
    const int p = s->parents[j];
    kx_fbx_connect(w, FBX_ID_MODEL(j), p < 0 ? 0 : FBX_ID_MODEL(p), NULL);
    kx_fbx_connect(w, FBX_ID_ATTR(j), FBX_ID_MODEL(j), NULL);
  }
  if (mesh)
    kx_fbx_connect_mesh(w, s, mesh);
  kx_fbx_connect_animation(w, m);
  kx_fbx_end(w);
}

int kx_export_fbx(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err) {
  const kx_skeleton *s = m->skel;
  if (!s || m->J != s->num_joints || m->T < 1 || !m->local_rot_mats || !m->root_positions)
    return kx_fail(err, KX_E_INTERNAL, "fbx: motion is not a normalised motion");
  if (s->parents[0] >= 0)
    return kx_fail(err, KX_E_INTERNAL, "fbx: skeleton %s does not start at its root", s->name);
  if (!(m->fps > 0.0) || !isfinite(m->fps))
    return kx_fail(err, KX_E_INTERNAL, "fbx: fps %g", m->fps);
  kx_glb_mesh mesh, *mp = NULL;
  if (kx_options_bool(o, "fbx_mesh")) {
    if (kx_glb_mesh_build(s, &mesh, err) < 0)
      return -1;
    mp = &mesh;
  }
  kx_fbx_w w;
  kx_fbx_w_init(&w, reserve_for(m, mp));
  header(&w);
  global_settings(&w, m);
  documents(&w);
  definitions(&w, s->num_joints, mp != NULL, mp ? kx_fbx_mesh_clusters(mp, s->num_joints) : 0);
  objects(&w, m, mp);
  connections(&w, m, mp);
  takes(&w, kx_fbx_ktime(m->T - 1, m->fps));
  int rc = kx_fbx_w_finish(&w, err);
  if (rc == 0)
    rc = kx_sink_write(sink, w.buf, w.len, err);
  kx_fbx_w_free(&w);
  if (mp)
    kx_glb_mesh_free(mp);
  return rc;
}
