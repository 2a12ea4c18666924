/* The G1's 29 MuJoCo hinges in Kimodo axes: angle from a local rotation (the CSV
 * exporter) and local rotation from an angle (the CSV importer), under both angle rules.
 *
 * Kimodo's G1 joint frames are MuJoCo's body frames in Kimodo axes: a local rotation the
 * robot can reach is L = Qk·R(θ, a_k), Qk = Kᵀ Q K the body quaternion, a_k = Kᵀ u the MJCF
 * axis u in Kimodo axes (a coordinate axis). With F = Qkᵀ, L' = F·L is the hinge rotation
 * alone.
 *   kimodo (Kimodo's rule): ax = atan2(L'21, L'22), ay = atan2(L'02, L'00),
 *     az = atan2(L'10, L'11); angle = (ax, ay, az)·a_f with a_f = F·a_k. Where the body
 *     quaternion tilts the axis (hip rolls, shoulder pitches) a_f is not a_k: those angles
 *     come out short by the factor a_k·a_f (0.985, 0.961), and past 90° one of the other
 *     two atan2s jumps to ±π.
 *   exact: the twist of L' about a_k, 2·atan2(q_xyz·a_k, q_w) with q_w >= 0, in (-π, π].
 * The inverse of either (kx_g1_hinge_rotation) is the rotation on the hinge, Qk·R(ψ, a_k),
 * whose angle under that rule, computed from the float32 matrix as stored, is θ. */
#ifndef KX_G1_HINGE_H
#define KX_G1_HINGE_H

#define KX_G1_HINGES 29

typedef enum kx_g1_rule { KX_G1_RULE_KIMODO, KX_G1_RULE_EXACT } kx_g1_rule;

typedef struct kx_g1_hinge_frame {
  int joint;  /* Kimodo joint index */
  int axis;   /* the coordinate axis a_k is (0 x, 1 y, 2 z) */
  int tilted; /* a_f differs from a_k */
  int pure;   /* a_k is exactly the coordinate axis `axis` */
  /* Fᵀ·R(ψ, a_k) = lin[0] + cos·lin[1] + sin·lin[2] (row-major), when pure */
  double lin[3][9];
  double F[9];  /* (Kᵀ Q K)ᵀ */
  double ak[3]; /* hinge axis in Kimodo axes, in the body's own frame */
  double af[3]; /* F·a_k normalised: Kimodo's projection weights */
  double scale; /* a_k·a_f: Kimodo's angle per radian turned, below 90° */
} kx_g1_hinge_frame;

typedef struct kx_g1_frames {
  double K[9]; /* kimodo_to_mujoco */
  kx_g1_hinge_frame h[KX_G1_HINGES];
} kx_g1_frames;

/* The constants of g1skel34, computed once per process. */
const kx_g1_frames *kx_g1_frames_get(void);

/* The hinge angle of L' = F·L (double, row-major) under rule. */
double kx_g1_hinge_angle(const kx_g1_hinge_frame *h, const double Lp[9], kx_g1_rule rule);

/* The hinge angle of a stored local rotation L (float32) under rule: L' = F·L in double,
 * then kx_g1_hinge_angle. The exporter and the inverse both use it, so they agree bit for
 * bit. */
double kx_g1_hinge_angle_of(const kx_g1_hinge_frame *h, const float L[9], kx_g1_rule rule);

/* The local rotation (float32, as a motion stores it) on hinge h whose angle under rule is
 * theta, to within float32 resolution (~6e-8 rad; most often the same float32); under
 * exact, angles outside (-π, π] come back wrapped; under kimodo, angles the rule cannot
 * give (the gaps its ±π jumps leave, |θ| beyond ~π) come back as the nearest it gives.
 * Returns kx_g1_hinge_angle_of(h, L, rule), the angle the stored L gives back. */
double kx_g1_hinge_rotation(const kx_g1_hinge_frame *h, double theta, kx_g1_rule rule, float L[9]);

/* kx_g1_hinge_rotation's rotation in closed form, Fᵀ·R(θ/scale, a_k) (θ wrapped under
 * exact), without solving for its float32 bits: its angle under rule is θ to float32
 * rounding (~1e-7 rad), not always θ's own float32. Where the closed form is not the
 * rotation the rule maps to θ (kimodo: past ±π, or a tilted hinge near 90°, where the rule
 * jumps) it is kx_g1_hinge_rotation. Returns the angle L stands for: θ as the rule reports
 * it (wrapped under exact), or kx_g1_hinge_rotation's. */
double kx_g1_hinge_rotation_near(const kx_g1_hinge_frame *h, double theta, kx_g1_rule rule,
                                 float L[9]);

/* kx_g1_hinge_rotation_near for the 29 hinges of one frame: theta[i] in hinge order, L the
 * frame's local rotations [J,3,3] (each hinge's joint written), ang[i] what each returns. */
void kx_g1_hinges_near(const kx_g1_frames *g1, const double theta[KX_G1_HINGES], kx_g1_rule rule,
                       float *L, double ang[KX_G1_HINGES]);
/* Only the ang[i] kx_g1_hinges_near gives, without its rotations: the closed form's angle
 * is θ as the rule reports it, so only the hinges it does not give are solved. */
void kx_g1_hinge_angles_near(const kx_g1_frames *g1, const double theta[KX_G1_HINGES],
                             kx_g1_rule rule, double ang[KX_G1_HINGES]);

/* Kimodo's own reader (qpos_to_motion_dict): Fᵀ·R(θ, a_f), the hinge turned about the
 * body-tilted axis, which neither rule inverts on the tilted hinges. */
void kx_g1_hinge_rotation_kimodo_reader(const kx_g1_hinge_frame *h, double theta, float L[9]);

#endif
