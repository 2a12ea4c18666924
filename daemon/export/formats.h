/* The table of export formats: adding a format is one exporter file and one entry in
 * formats.c.
 * Rule: a format whose export_fn is NULL is named by the protocol but not implemented; a
 * request naming it gets unsupported_format, and it is never a default (whatever its
 * `defaults` bits say). A format asked for a skeleton outside `skeletons` is
 * unsupported_format too. */
#ifndef KX_FORMATS_H
#define KX_FORMATS_H

#include "motion.h"
#include "sink.h"

typedef int (*kx_export_fn)(const kx_motion *m, kx_sink *sink, kx_error *err);

#define KX_SKEL_BIT(id) (1u << (id))
#define KX_SKEL_SOMA_BITS (KX_SKEL_BIT(KX_SKEL_SOMA30) | KX_SKEL_BIT(KX_SKEL_SOMA77))

typedef struct kx_format_desc {
  const char *name;        /* as in the request: "npz", "bvh", "csv", "amass" */
  unsigned skeletons;      /* KX_SKEL_BIT set of input skeletons it applies to */
  unsigned defaults;       /* skeletons for which it is written when formats is absent */
  kx_export_fn export_fn;  /* NULL: named by the protocol but not implemented yet */
  /* naming, see proto/PROTOCOL.md: one sample "<stem><single_suffix>",
   * several "<stem>/<multi_prefix or base_>NN<multi_ext>" */
  const char *single_suffix; /* ".npz", "_amass.npz" */
  const char *multi_prefix;  /* NULL: "<basename>_"; "amass_" */
  const char *multi_ext;     /* ".npz" */
} kx_format_desc;

/* NULL when the name is unknown. */
const kx_format_desc *kx_format_find(const char *name);
const kx_format_desc *kx_format_at(int i); /* NULL past the end */
int kx_format_count(void);

/* Exporters: one file each under daemon/export/ */
int kx_export_npz(const kx_motion *m, kx_sink *sink, kx_error *err);       /* npz.c */
int kx_export_bvh(const kx_motion *m, kx_sink *sink, kx_error *err);       /* bvh.c */
int kx_export_qpos_csv(const kx_motion *m, kx_sink *sink, kx_error *err);  /* qpos_csv.c */
int kx_export_amass(const kx_motion *m, kx_sink *sink, kx_error *err);     /* amass.c */

#endif
