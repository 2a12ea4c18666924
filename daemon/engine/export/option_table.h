/* The format options, each one descriptor (option_table.c). */
#ifndef KX_EXPORT_OPTION_TABLE_H
#define KX_EXPORT_OPTION_TABLE_H

#include "export/options.h"

extern const kx_option_desc kx_opt_compress;
extern const kx_option_desc kx_opt_bvh_rest;
extern const kx_option_desc kx_opt_bvh_euler;
extern const kx_option_desc kx_opt_g1_projection;
extern const kx_option_desc kx_opt_csv_header;
extern const kx_option_desc kx_opt_csv_quat;
extern const kx_option_desc kx_opt_csv_layout;
extern const kx_option_desc kx_opt_amass_z_up;
extern const kx_option_desc kx_opt_betas;
extern const kx_option_desc kx_opt_glb_mesh;
extern const kx_option_desc kx_opt_fbx_mesh;
extern const kx_option_desc kx_opt_tracker_fps;

/* Every option, NULL-terminated. */
extern const kx_option_desc *const kx_option_table[];

#endif
