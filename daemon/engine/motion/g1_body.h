/* Forward kinematics of the Unitree G1 MJCF (Kimodo's g1.xml, whose <body> poses equal
 * mjlab's G1 model): every body frame's world pose and velocity from a MuJoCo qpos and qvel,
 * as mj_kinematics and mj_objectVelocity (mjOBJ_XBODY, world orientation) give them. MuJoCo
 * axes (z up), quaternions w x y z, bodies in the MJCF's depth-first order (pelvis first).
 *
 * qpos [36]: pelvis position, pelvis quaternion (normalised here, as MuJoCo does), the 29
 * hinge angles in MJCF joint order; hinge i turns body i + 1 about its own origin.
 * qvel [35]: pelvis linear velocity (world), pelvis angular velocity (world, unlike
 * MuJoCo's free-joint qvel, which holds it in the body frame), the 29 hinge rates. */
#ifndef KX_G1_BODY_H
#define KX_G1_BODY_H

#define KX_G1_BODIES 30
#define KX_G1_QPOS 36
#define KX_G1_QVEL 35

typedef struct kx_g1_body {
  const char *name;  /* "left_hip_pitch_link" */
  const char *joint; /* its hinge, "left_hip_pitch_joint"; "floating_base_joint" (free) */
  int parent;        /* body index, -1 for the pelvis */
  double pos[3];     /* <body pos>: in the parent's frame */
  double quat[4];    /* <body quat>, normalised (MuJoCo normalises at compile) */
  int axis;          /* the hinge axis, a coordinate axis of the body (0 x, 1 y, 2 z) */
} kx_g1_body;

/* The 30 bodies (g1_body_table.c). */
const kx_g1_body *kx_g1_body_table(void);

/* One frame's body states, world frame. */
typedef struct kx_g1_pose {
  double pos[KX_G1_BODIES][3];
  double quat[KX_G1_BODIES][4];
  double rot[KX_G1_BODIES][9]; /* the same rotations as matrices, row-major */
} kx_g1_pose;

/* Body poses from qpos. */
void kx_g1_forward(const double qpos[KX_G1_QPOS], kx_g1_pose *pose);

/* Body frame velocities (J · qvel) at pose: linear at each body's origin, angular. */
void kx_g1_velocity(const kx_g1_pose *pose, const double qvel[KX_G1_QVEL],
                    double lin[KX_G1_BODIES][3], double ang[KX_G1_BODIES][3]);

#endif
