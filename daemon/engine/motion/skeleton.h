/* Skeleton tables (generated into skeleton_tables.c by scripts/gen_skeletons.py from
 * Kimodo's skeleton definitions). Kimodo axes: right-handed, Y up, +Z forward, metres;
 * matrices row-major, acting on column vectors. */
#ifndef KX_SKELETON_H
#define KX_SKELETON_H

typedef enum kx_skel_id {
  KX_SKEL_SOMA30,
  KX_SKEL_SOMA77,
  KX_SKEL_G1SKEL34,
  KX_SKEL_SMPLX22,
  KX_SKEL_COUNT
} kx_skel_id;

typedef struct kx_g1_hinge {
  const char *mujoco_joint; /* "left_hip_pitch_joint" */
  const char *mujoco_body;  /* "left_hip_pitch_link" */
  const char *kimodo_joint; /* "left_hip_pitch_skel" */
  int kimodo_index;
  double axis_mujoco[3];
  double body_quat_wxyz[4];
  double range_rad[2];
} kx_g1_hinge;

typedef struct kx_skeleton {
  kx_skel_id id;
  const char *name;
  int num_joints;
  const char *const *joint_names;
  const int *parents;                /* -1 for the root; parents[j] < j */
  const double (*neutral_joints)[3]; /* rest positions, metres */

  /* somaskel77 only (NULL elsewhere) */
  const double (*bvh_neutral_joints)[3];
  const float (*t_pose_global_offsets)[9]; /* standard_t_pose_global_offsets_rots */
  const float (*relaxed_hands_local)[9];   /* relaxed_hands_rest_pose_local_rots */
  /* somaskel30 only */
  const int *index_in_somaskel77;
  /* g1skel34 only */
  const float (*rest_pose_local_rots)[9];
  const kx_g1_hinge *hinges;
  int num_hinges;
  const double (*kimodo_to_mujoco)[3];
  /* smplx22 only */
  const float *betas16;
  const double *mean_hands_axis_angle_90;
} kx_skeleton;

const kx_skeleton *kx_skeleton_get(kx_skel_id id);
/* "somaskel30", ...; NULL for out-of-range. */
const char *kx_skel_name(kx_skel_id id);
/* The skeleton's joint count; 0 for out-of-range. */
int kx_skel_joints(kx_skel_id id);
/* The skeleton of that exact name; KX_SKEL_COUNT when none. */
kx_skel_id kx_skel_from_name(const char *name);
/* Index of a joint by name, -1 when absent. */
int kx_skeleton_joint(const kx_skeleton *s, const char *name);

#endif
