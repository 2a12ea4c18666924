/* Every format option, each once: the rows of the format table (formats.c) list the ones
 * their exporter reads, and options.c validates them generically. */
#include "export/option_table.h"

#include <stddef.h>

static const char *const g1_projections[] = {"kimodo", "exact", NULL};
static const char *const bvh_rests[] = {"bones_seed", "standard_tpose", NULL};
static const char *const bvh_eulers[] = {"wrapped", "continuous", "unwrapped", NULL};
static const char *const csv_quats[] = {"wxyz", "xyzw", NULL};
static const char *const csv_layouts[] = {"kimodo", "bones_seed", NULL};

const kx_option_desc kx_opt_compress = {
    "compress", KX_OPT_BOOL, 0, NULL, 0, "NPZ members deflated instead of stored"};
const kx_option_desc kx_opt_g1_projection = {
    "g1_projection",
    KX_OPT_CHOICE,
    0,
    g1_projections,
    0,
    "hinge angle from a 3-DoF local rotation: Kimodo's rule, or the exact twist"};
const kx_option_desc kx_opt_csv_header = {
    "csv_header", KX_OPT_BOOL, 0, NULL, 0, "first line names the 36 columns"};
const kx_option_desc kx_opt_csv_quat = {
    "csv_quat", KX_OPT_CHOICE,
    0,          csv_quats,
    0,          "root quaternion column order: Kimodo's w x y z, or x y z w (motion trackers)"};
const kx_option_desc kx_opt_csv_layout = {
    "csv_layout",
    KX_OPT_CHOICE,
    0,
    csv_layouts,
    0,
    "columns: Kimodo's qpos (metres, quaternion, radians), or BONES-SEED's (Frame, "
    "centimetres, extrinsic XYZ Euler degrees, degrees; always a header)"};
const kx_option_desc kx_opt_bvh_rest = {
    "bvh_rest",
    KX_OPT_CHOICE,
    0,
    bvh_rests,
    0,
    "rest pose: the BONES-SEED layout, or Kimodo's standard T-pose (--bvh_standard_tpose)"};
const kx_option_desc kx_opt_bvh_euler = {
    "bvh_euler",
    KX_OPT_CHOICE,
    0,
    bvh_eulers,
    0,
    "Euler angles: Kimodo's own text (each frame's atan2 angles, Python's repr of six "
    "decimals), continuous (the equivalent Z-Y-X triple nearest the frame before), or "
    "unwrapped (each channel unwrapped over the frames, \"%.6f\")"};
const kx_option_desc kx_opt_glb_mesh = {
    "glb_mesh", KX_OPT_BOOL, 1, NULL, 0, "a skinned solid per bone; false: the skeleton alone"};
const kx_option_desc kx_opt_fbx_mesh = {
    "fbx_mesh", KX_OPT_BOOL, 1, NULL, 0, "a skinned solid per bone; false: the skeleton alone"};
const kx_option_desc kx_opt_amass_z_up = {
    "amass_z_up", KX_OPT_BOOL, 1, NULL, 0, "AMASS arrays turned to z-up (as AMASS stores them)"};
const kx_option_desc kx_opt_betas = {
    "betas", KX_OPT_FLOATS,
    0,       NULL,
    300,     "SMPL-X shape coefficients written to the AMASS file (default: the skeleton's 16)"};

const kx_option_desc kx_opt_tracker_fps = {
    "tracker_fps", KX_OPT_RATE, 50,
    NULL,          0,           "the tracker NPZ's frame rate in Hz, mjlab's output_fps"};

/* In the order the format rows first name them (the order of --help and of an option set). */
const kx_option_desc *const kx_option_table[] = {&kx_opt_compress,
                                                 &kx_opt_bvh_rest,
                                                 &kx_opt_bvh_euler,
                                                 &kx_opt_g1_projection,
                                                 &kx_opt_csv_header,
                                                 &kx_opt_csv_quat,
                                                 &kx_opt_csv_layout,
                                                 &kx_opt_amass_z_up,
                                                 &kx_opt_betas,
                                                 &kx_opt_glb_mesh,
                                                 &kx_opt_fbx_mesh,
                                                 &kx_opt_tracker_fps,
                                                 NULL};
