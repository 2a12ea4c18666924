/* Reads our FBX files with Assimp (Debian's libassimp-dev, no post-processing) and checks
 * what it built against the motion: exactly one animation; one node per joint, named as
 * the skeleton and parented as it; one channel per joint with a key per frame at t / fps
 * seconds (key time / mTicksPerSecond); and, sampling the channels' keys through the node
 * hierarchy (nodes without a channel keep their own transformation), every joint's world
 * position within --tol-mm (default 1 mm) of posed_joints on the first, middle and last
 * frame and 10 more spread over the clip. Positions are read in centimetres (the file's
 * UnitScaleFactor 1) and compared in metres.
 *
 *   fbx_assimp FILE...
 *       imports each motion file (a Kimodo example motion.npz, an AMASS npz), exports every
 *       sample in process with kx_export_fbx, with and without fbx_mesh, and checks it;
 *   fbx_assimp --fbx FILE.fbx --posed POSED.npz --skeleton NAME --fps F
 *       checks a file written elsewhere against POSED.npz's posed_joints [T,J,3].
 * Exit 1 when a check fails. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <assimp/cimport.h>
#include <assimp/scene.h>

#include "export/formats.h"
#include "import/import.h"
#include "import/npz_read.h"
#include "motion/skeleton.h"

#define N_SPREAD 10

static double tol_mm = 1.0;

typedef struct expect {
  const kx_skeleton *s;
  int T;
  double fps;
  const float *posed; /* [T,J,3] metres */
} expect;

static const struct aiNode *find_node(const struct aiNode *n, const char *name, int *count) {
  const struct aiNode *hit = strcmp(n->mName.data, name) == 0 ? n : NULL;
  if (hit)
    (*count)++;
  for (unsigned i = 0; i < n->mNumChildren; i++) {
    const struct aiNode *h = find_node(n->mChildren[i], name, count);
    if (h && !hit)
      hit = h;
  }
  return hit;
}

static const struct aiNodeAnim *channel_of(const struct aiAnimation *a, const char *name) {
  for (unsigned i = 0; i < a->mNumChannels; i++)
    if (strcmp(a->mChannels[i]->mNodeName.data, name) == 0)
      return a->mChannels[i];
  return NULL;
}

/* 4x4 row-major, column vectors (Assimp's convention). */
static void mat_from_ai(const struct aiMatrix4x4 *m, double o[16]) {
  const float *f = &m->a1;
  for (int i = 0; i < 16; i++) o[i] = f[i];
}

static void mat_mul(const double a[16], const double b[16], double o[16]) {
  double r[16];
  for (int i = 0; i < 4; i++)
    for (int j = 0; j < 4; j++) {
      double s = 0;
      for (int k = 0; k < 4; k++) s += a[i * 4 + k] * b[k * 4 + j];
      r[i * 4 + j] = s;
    }
  memcpy(o, r, sizeof r);
}

/* A node's local transform at key t: its channel's keys (T R S), else its own matrix. */
static void local_at(const struct aiAnimation *a, const struct aiNode *n, int t, double o[16]) {
  const struct aiNodeAnim *c = channel_of(a, n->mName.data);
  if (!c) {
    mat_from_ai(&n->mTransformation, o);
    return;
  }
  double x = 0, y = 0, z = 0, qw = 1, qx = 0, qy = 0, qz = 0, sx = 1, sy = 1, sz = 1;
  if (c->mNumPositionKeys) {
    const struct aiVector3D *p =
        &c->mPositionKeys[(unsigned)t < c->mNumPositionKeys ? t : 0].mValue;
    x = p->x, y = p->y, z = p->z;
  }
  if (c->mNumRotationKeys) {
    const struct aiQuaternion *q =
        &c->mRotationKeys[(unsigned)t < c->mNumRotationKeys ? t : 0].mValue;
    qw = q->w, qx = q->x, qy = q->y, qz = q->z;
  }
  if (c->mNumScalingKeys) {
    const struct aiVector3D *s = &c->mScalingKeys[(unsigned)t < c->mNumScalingKeys ? t : 0].mValue;
    sx = s->x, sy = s->y, sz = s->z;
  }
  const double R[9] = {
      1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw),     2 * (qx * qz + qy * qw),
      2 * (qx * qy + qz * qw),     1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw),
      2 * (qx * qz - qy * qw),     2 * (qy * qz + qx * qw),     1 - 2 * (qx * qx + qy * qy)};
  const double s[3] = {sx, sy, sz}, tr[3] = {x, y, z};
  memset(o, 0, 16 * sizeof(double));
  for (int i = 0; i < 3; i++) {
    for (int j = 0; j < 3; j++) o[i * 4 + j] = R[i * 3 + j] * s[j];
    o[i * 4 + 3] = tr[i];
  }
  o[15] = 1;
}

static void world_at(const struct aiAnimation *a, const struct aiNode *n, int t, double o[16]) {
  local_at(a, n, t, o);
  for (const struct aiNode *p = n->mParent; p; p = p->mParent) {
    double l[16];
    local_at(a, p, t, l);
    mat_mul(l, o, o);
  }
}

static int fail(const char *what, const char *fmt, const char *arg) {
  printf("FAIL %s: ", what);
  printf(fmt, arg);
  printf("\n");
  return 1;
}

/* The frames to sample: first, middle, last and N_SPREAD more spread over the clip. */
static int frames_of(int T, int *out) {
  int n = 0;
  out[n++] = 0, out[n++] = T / 2, out[n++] = T - 1;
  for (int k = 1; k <= N_SPREAD && T > 3; k++) out[n++] = (int)((long)k * (T - 1) / (N_SPREAD + 1));
  return n;
}

/* Checks one file's bytes; returns 0 or 1 (printed). */
static int check_fbx(const char *what, const void *buf, size_t len, const expect *e) {
  const struct aiScene *sc = aiImportFileFromMemory(buf, (unsigned)len, 0, "fbx");
  if (!sc)
    return fail(what, "assimp: %s", aiGetErrorString());
  const kx_skeleton *s = e->s;
  const int J = s->num_joints;
  int bad = 0;
  double worst = 0, tmax = 0;
  int wf = 0, wj = 0;
  if (sc->mNumAnimations != 1) {
    bad = fail(what, "%s animations, want 1", sc->mNumAnimations == 0 ? "no" : "several");
    goto out;
  }
  const struct aiAnimation *a = sc->mAnimations[0];
  if (a->mNumChannels != (unsigned)J) {
    printf("FAIL %s: %u channels, want %d\n", what, a->mNumChannels, J);
    bad = 1;
    goto out;
  }
  const struct aiNode *nodes[KX_MOTION_MAX_JOINTS];
  for (int j = 0; j < J; j++) {
    int count = 0;
    nodes[j] = find_node(sc->mRootNode, s->joint_names[j], &count);
    const struct aiNodeAnim *c = channel_of(a, s->joint_names[j]);
    if (count != 1 || !c) {
      bad = fail(what, "joint %s: not one node with a channel", s->joint_names[j]);
      goto out;
    }
    const int p = s->parents[j];
    if (p >= 0 && nodes[j]->mParent != nodes[p]) {
      bad = fail(what, "joint %s: parent is not the skeleton's", s->joint_names[j]);
      goto out;
    }
    if (c->mNumRotationKeys != (unsigned)e->T ||
        (j == 0 && c->mNumPositionKeys != (unsigned)e->T)) {
      printf("FAIL %s: joint %s has %u rotation and %u position keys, want %d\n", what,
             s->joint_names[j], c->mNumRotationKeys, c->mNumPositionKeys, e->T);
      bad = 1;
      goto out;
    }
    const double tps = a->mTicksPerSecond > 0 ? a->mTicksPerSecond : 1.0;
    for (int t = 0; t < e->T; t++) {
      const double dt = fabs(c->mRotationKeys[t].mTime / tps - t / e->fps);
      if (dt > tmax)
        tmax = dt;
    }
  }
  if (tmax > 1e-6) {
    printf("FAIL %s: key times up to %.6f s off t / fps\n", what, tmax);
    bad = 1;
    goto out;
  }
  int frames[3 + N_SPREAD], nf = frames_of(e->T, frames);
  for (int i = 0; i < nf; i++) {
    const int t = frames[i];
    for (int j = 0; j < J; j++) {
      double W[16];
      world_at(a, nodes[j], t, W);
      const float *want = e->posed + ((size_t)t * J + j) * 3;
      for (int k = 0; k < 3; k++) {
        const double d = fabs(W[k * 4 + 3] / 100.0 - want[k]) * 1000.0;
        if (d > worst)
          worst = d, wf = t, wj = j;
      }
    }
  }
  if (worst > tol_mm) {
    printf("FAIL %s: frame %d joint %s is %.4f mm off posed_joints\n", what, wf, s->joint_names[wj],
           worst);
    bad = 1;
    goto out;
  }
  printf("ok %s: %d joints, %d channels, %d keys, %d frames sampled, max %.5f mm (frame %d %s), "
         "key times within %.2g s\n",
         what, J, a->mNumChannels, e->T, nf, worst, wf, s->joint_names[wj], tmax);
out:
  aiReleaseImport(sc);
  return bad;
}

static int check_motion_file(const char *path) {
  kx_imported im;
  kx_error err;
  kx_import_options io = {0};
  if (kx_import_file(path, KX_IMPORT_AUTO, &io, &im, &err) < 0) {
    printf("FAIL %s: %s\n", path, err.message);
    return 1;
  }
  int bad = 0;
  for (int i = 0; i < im.n; i++) {
    const kx_motion *m = &im.motions[i];
    for (int mesh = 1; mesh >= 0; mesh--) {
      kx_option_set opts;
      kx_options_init(&opts);
      kx_options_set_bool(&opts, "fbx_mesh", mesh, &err);
      kx_mem_sink ms;
      kx_mem_sink_init(&ms);
      char what[600];
      snprintf(what, sizeof what, "%s[%d] %s%s", path, i, m->skel->name, mesh ? "" : " (no mesh)");
      if (kx_export_fbx(m, &opts, &ms.base, &err) < 0) {
        printf("FAIL %s: export: %s\n", what, err.message);
        bad = 1;
      } else {
        const expect e = {m->skel, m->T, m->fps, m->posed_joints};
        bad |= check_fbx(what, ms.data, ms.len, &e);
      }
      kx_mem_sink_release(&ms);
    }
  }
  kx_imported_free(&im);
  return bad;
}

static int check_written(const char *fbx, const char *posed, const char *skel, double fps) {
  const kx_skel_id id = kx_skel_from_name(skel);
  if (id == KX_SKEL_COUNT)
    return fail(fbx, "unknown skeleton %s", skel);
  const kx_skeleton *s = kx_skeleton_get(id);
  kx_npz z;
  kx_error err;
  if (kx_npz_read_file(posed, &z, &err) < 0)
    return fail(fbx, "%s", err.message);
  const kx_npz_array *p = kx_npz_get(&z, "posed_joints");
  int bad = 1;
  if (!p || strcmp(p->descr, "<f4") != 0 || p->ndim != 3 ||
      p->shape[1] != (uint64_t)s->num_joints || p->shape[2] != 3) {
    fail(fbx, "%s: no float32 posed_joints [T,J,3]", posed);
    goto out;
  }
  FILE *f = fopen(fbx, "rb");
  if (!f) {
    fail(fbx, "%s", "cannot open");
    goto out;
  }
  fseek(f, 0, SEEK_END);
  long n = ftell(f);
  fseek(f, 0, SEEK_SET);
  void *buf = malloc(n > 0 ? (size_t)n : 1);
  const int ok = buf && fread(buf, 1, (size_t)n, f) == (size_t)n;
  fclose(f);
  if (ok) {
    const expect e = {s, (int)p->shape[0], fps, p->data};
    bad = check_fbx(fbx, buf, (size_t)n, &e);
  } else {
    fail(fbx, "%s", "cannot read");
  }
  free(buf);
out:
  kx_npz_free(&z);
  return bad;
}

int main(int argc, char **argv) {
  const char *fbx = NULL, *posed = NULL, *skel = NULL;
  double fps = 30.0;
  int bad = 0, files = 0;
  for (int i = 1; i < argc; i++) {
    if (strcmp(argv[i], "--tol-mm") == 0 && i + 1 < argc)
      tol_mm = atof(argv[++i]);
    else if (strcmp(argv[i], "--fbx") == 0 && i + 1 < argc)
      fbx = argv[++i];
    else if (strcmp(argv[i], "--posed") == 0 && i + 1 < argc)
      posed = argv[++i];
    else if (strcmp(argv[i], "--skeleton") == 0 && i + 1 < argc)
      skel = argv[++i];
    else if (strcmp(argv[i], "--fps") == 0 && i + 1 < argc)
      fps = atof(argv[++i]);
    else
      bad |= check_motion_file(argv[i]), files++;
  }
  if (fbx) {
    if (!posed || !skel) {
      fprintf(stderr, "fbx_assimp: --fbx needs --posed and --skeleton\n");
      return 2;
    }
    bad |= check_written(fbx, posed, skel, fps);
  } else if (files == 0) {
    fprintf(stderr, "usage: fbx_assimp MOTION... | --fbx F --posed P.npz --skeleton S --fps F\n");
    return 2;
  }
  return bad ? 1 : 0;
}
