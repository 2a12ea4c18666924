/* GLB exporter: the container (header, chunks, 4-byte alignment), the glTF document read
 * back with cJSON (nodes, skin, mesh, animation, min/max, extras) against the skeleton and
 * a synthetic motion, the inverse bind matrices and key data in the BIN chunk, glb_mesh
 * false, and the error paths (a sink that fails, a motion that is not normalised). */
#include <cjson/cJSON.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "export/formats.h"
#include "motion/motion.h"
#include "motion/rotation.h"
#include "motion/skeleton.h"

#define T_FRAMES 7

/* A motion of T_FRAMES frames on skeleton id: joint j turns about a tilted axis by 10°·t·j
 * (some past 180°, so quaternion signs matter), the root moves. */
static void make_motion(kx_skel_id id, kx_motion *m) {
  const kx_skeleton *s = kx_skeleton_get(id);
  const int J = s->num_joints;
  float *loc = malloc(sizeof(float) * T_FRAMES * J * 9),
        *root = malloc(sizeof(float) * T_FRAMES * 3);
  assert_non_null(loc);
  assert_non_null(root);
  for (int t = 0; t < T_FRAMES; t++) {
    root[t * 3 + 0] = 0.1f * t, root[t * 3 + 1] = 0.9f, root[t * 3 + 2] = -0.05f * t;
    for (int j = 0; j < J; j++) {
      double a = 10.0 * t * (j % 5) * M_PI / 180.0, aa[3] = {0.6 * a, 0.8 * a, 0.0}, r[9];
      kx_axis_angle_to_mat3(aa, r);
      kx_mat3_to_f32(r, loc + ((size_t)t * J + j) * 9);
    }
  }
  const uint64_t rs[4] = {T_FRAMES, (uint64_t)J, 3, 3}, ps[2] = {T_FRAMES, 3};
  const kx_array_view views[2] = {{"local_rot_mats", KX_DT_F4, 4, rs, loc},
                                  {"root_positions", KX_DT_F4, 2, ps, root}};
  const kx_motion_input in = {id, T_FRAMES, 25.0, 0, 2, views, 0, 0};
  kx_error err = {0};
  if (kx_motion_build(&in, m, &err) < 0)
    fail_msg("build: %s", err.message);
  free(loc);
  free(root);
}

static uint32_t u32(const uint8_t *p) {
  uint32_t v;
  memcpy(&v, p, 4);
  return v;
}

typedef struct glb {
  uint8_t *data;
  size_t len;
  cJSON *doc;
  const uint8_t *bin;
  uint32_t bin_len;
} glb;

static void export_glb(const kx_motion *m, const kx_option_set *o, glb *g) {
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  kx_error err = {0};
  if (kx_export_glb(m, o, &ms.base, &err) < 0)
    fail_msg("glb: %s", err.message);
  g->data = ms.data, g->len = ms.len;
  assert_int_equal(u32(g->data), 0x46546C67u);
  assert_int_equal(u32(g->data + 4), 2);
  assert_int_equal(u32(g->data + 8), g->len);
  const uint32_t jlen = u32(g->data + 12);
  assert_int_equal(jlen % 4, 0);
  assert_int_equal(u32(g->data + 16), 0x4E4F534Au);
  g->doc = cJSON_ParseWithLength((const char *)g->data + 20, jlen);
  assert_non_null(g->doc);
  g->bin_len = u32(g->data + 20 + jlen);
  assert_int_equal(g->bin_len % 4, 0);
  assert_int_equal(u32(g->data + 24 + jlen), 0x004E4942u);
  assert_int_equal(28 + jlen + g->bin_len, g->len);
  g->bin = g->data + 28 + jlen;
}

static void glb_free(glb *g) {
  cJSON_Delete(g->doc);
  free(g->data);
}

static const cJSON *at(const cJSON *o, const char *key, int i) {
  const cJSON *a = cJSON_GetObjectItemCaseSensitive(o, key);
  assert_non_null(a);
  const cJSON *v = i < 0 ? a : cJSON_GetArrayItem(a, i);
  assert_non_null(v);
  return v;
}

static int geti(const cJSON *o, const char *key) {
  const cJSON *v = cJSON_GetObjectItemCaseSensitive(o, key);
  return v ? v->valueint : 0;
}

/* The accessor's first float and where it lies; its view and offset 4-byte aligned. */
static const float *accessor_floats(const glb *g, int i, int *count) {
  const cJSON *a = at(g->doc, "accessors", i);
  const cJSON *v = at(g->doc, "bufferViews", geti(a, "bufferView"));
  size_t off = (size_t)geti(v, "byteOffset") + (size_t)geti(a, "byteOffset");
  assert_int_equal(off % 4, 0);
  assert_int_equal(geti(a, "componentType"), 5126);
  assert_true(off + (size_t)geti(v, "byteLength") - (size_t)geti(a, "byteOffset") <= g->bin_len);
  *count = geti(a, "count");
  return (const float *)(g->bin + off);
}

static void check_skeleton(kx_skel_id id) {
  kx_motion m;
  make_motion(id, &m);
  const kx_skeleton *s = m.skel;
  const int J = s->num_joints;
  glb g;
  export_glb(&m, NULL, &g);
  const cJSON *asset = at(g.doc, "asset", -1);
  assert_string_equal(at(asset, "version", -1)->valuestring, "2.0");
  assert_non_null(strstr(at(asset, "generator", -1)->valuestring, "kimodo-exportd "));
  assert_string_equal(at(at(asset, "extras", -1), "skeleton", -1)->valuestring, s->name);
  assert_true(at(at(asset, "extras", -1), "fps", -1)->valuedouble == 25.0);
  assert_int_equal(cJSON_GetArraySize(at(g.doc, "nodes", -1)), J + 1);
  for (int j = 0; j < J; j++) {
    const cJSON *n = at(g.doc, "nodes", j);
    assert_string_equal(at(n, "name", -1)->valuestring, s->joint_names[j]);
    for (int k = 0; k < 3; k++) {
      double want = s->neutral_joints[j][k] - (j ? s->neutral_joints[s->parents[j]][k] : 0.0);
      assert_true(fabs(at(n, "translation", k)->valuedouble - want) < 1e-6);
    }
    const cJSON *kids = cJSON_GetObjectItemCaseSensitive(n, "children");
    for (int c = 0; kids && c < cJSON_GetArraySize(kids); c++)
      assert_int_equal(s->parents[cJSON_GetArrayItem(kids, c)->valueint], j);
  }
  /* inverse bind matrices: translation by minus the neutral joint */
  int n;
  const float *ibm = accessor_floats(&g, geti(at(g.doc, "skins", 0), "inverseBindMatrices"), &n);
  assert_int_equal(n, J);
  for (int j = 0; j < J; j++)
    for (int k = 0; k < 3; k++)
      assert_true(fabsf(ibm[j * 16 + 12 + k] + (float)s->neutral_joints[j][k]) < 1e-6f);
  /* POSITION carries min/max that bound its data */
  const cJSON *prim = at(at(g.doc, "meshes", 0), "primitives", 0);
  const int pa = geti(at(prim, "attributes", -1), "POSITION");
  const float *pos = accessor_floats(&g, pa, &n);
  assert_true(n >= 6 * (J - 1) * 8 / 10 && n <= 6 * (J - 1));
  for (int i = 0; i < n * 3; i++) {
    assert_true(pos[i] >= (float)at(at(g.doc, "accessors", pa), "min", i % 3)->valuedouble);
    assert_true(pos[i] <= (float)at(at(g.doc, "accessors", pa), "max", i % 3)->valuedouble);
  }
  /* the animation: J rotation channels with the motion's locals, the root's translation */
  const cJSON *anim = at(g.doc, "animations", 0);
  assert_int_equal(cJSON_GetArraySize(at(anim, "channels", -1)), J + 1);
  for (int c = 0; c <= J; c++) {
    const cJSON *ch = at(anim, "channels", c), *sm = at(anim, "samplers", geti(ch, "sampler"));
    assert_string_equal(at(sm, "interpolation", -1)->valuestring, "LINEAR");
    const int node = geti(at(ch, "target", -1), "node");
    const char *path = at(at(ch, "target", -1), "path", -1)->valuestring;
    const float *times = accessor_floats(&g, geti(sm, "input"), &n);
    assert_int_equal(n, T_FRAMES);
    assert_non_null(
        cJSON_GetObjectItemCaseSensitive(at(g.doc, "accessors", geti(sm, "input")), "max"));
    for (int t = 0; t < T_FRAMES; t++) assert_true(times[t] == (float)(t / 25.0));
    const float *out = accessor_floats(&g, geti(sm, "output"), &n);
    assert_int_equal(n, T_FRAMES);
    for (int t = 0; t < T_FRAMES; t++) {
      if (strcmp(path, "translation") == 0) {
        assert_int_equal(node, 0);
        for (int k = 0; k < 3; k++) assert_true(out[t * 3 + k] == m.root_positions[t * 3 + k]);
        continue;
      }
      assert_string_equal(path, "rotation");
      const double q[4] = {out[t * 4 + 3], out[t * 4], out[t * 4 + 1], out[t * 4 + 2]};
      double r[9], l[9];
      kx_quat_to_mat3(q, r);
      kx_mat3_from_f32(m.local_rot_mats + ((size_t)t * J + node) * 9, l);
      assert_true(kx_mat3_angle_between(r, l) < 1e-3);
      if (t > 0) /* neighbouring keys in one hemisphere */
        assert_true(out[t * 4] * out[t * 4 - 4] + out[t * 4 + 1] * out[t * 4 - 3] +
                        out[t * 4 + 2] * out[t * 4 - 2] + out[t * 4 + 3] * out[t * 4 - 1] >=
                    0);
    }
  }
  glb_free(&g);
  /* glb_mesh false: no mesh, no body node, the same skeleton and animation */
  kx_option_set o;
  kx_options_init(&o);
  kx_options_set_bool(&o, "glb_mesh", 0, NULL);
  export_glb(&m, &o, &g);
  assert_null(cJSON_GetObjectItemCaseSensitive(g.doc, "meshes"));
  assert_int_equal(cJSON_GetArraySize(at(g.doc, "nodes", -1)), J);
  assert_int_equal(cJSON_GetArraySize(at(at(g.doc, "animations", 0), "channels", -1)), J + 1);
  glb_free(&g);
  kx_motion_free(&m);
}

static void test_every_skeleton(void **state) {
  (void)state;
  check_skeleton(KX_SKEL_SOMA30); /* exported on somaskel77 */
  check_skeleton(KX_SKEL_G1SKEL34);
  check_skeleton(KX_SKEL_SMPLX22);
}

static int failing_write(kx_sink *s, const void *buf, size_t len, kx_error *err) {
  (void)s, (void)buf, (void)len;
  return kx_fail(err, KX_E_IO_ERROR, "write x.glb: No space left on device");
}

static void test_errors(void **state) {
  (void)state;
  kx_motion m;
  make_motion(KX_SKEL_G1SKEL34, &m);
  kx_sink bad = {.write = failing_write};
  kx_error err = {0};
  assert_int_equal(kx_export_glb(&m, NULL, &bad, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
  float *keep = m.local_rot_mats;
  m.local_rot_mats = NULL;
  kx_mem_sink ms;
  kx_mem_sink_init(&ms);
  assert_int_equal(kx_export_glb(&m, NULL, &ms.base, &err), -1);
  assert_int_equal(err.code, KX_E_INTERNAL);
  assert_int_equal(ms.len, 0);
  m.local_rot_mats = keep;
  kx_mem_sink_release(&ms);
  kx_motion_free(&m);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_every_skeleton),
      cmocka_unit_test(test_errors),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
