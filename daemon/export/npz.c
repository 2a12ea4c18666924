/* The Kimodo NPZ: the motion's arrays as float32 (foot_contacts bool), in Kimodo's key
 * order, then pass-through extras in request order. The motion's buffers go to the zip
 * writer as they are: they are already little-endian float32 in C order. */
#include "formats.h"
#include "npz_writer.h"

_Static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
               "npz.c writes host float buffers as '<f4'");

static const char *extra_descr(kx_dtype dt) {
  switch (dt) {
  case KX_DT_F4: return "<f4";
  case KX_DT_F8: return "<f8";
  case KX_DT_B1: return "|b1";
  case KX_DT_U1: return "|u1";
  }
  return NULL;
}

static int add(kx_npz_writer *w, const char *key, const char *descr, int ndim,
               const uint64_t *shape, const void *data, size_t itemsize, kx_error *err) {
  uint64_t n = itemsize;
  for (int i = 0; i < ndim; i++)
    n *= shape[i];
  return kx_npz_add(w, key, descr, ndim, shape, data, (size_t)n, err);
}

int kx_export_npz(const kx_motion *m, kx_sink *sink, kx_error *err) {
  if (m->T < 1 || m->J < 1)
    return kx_fail(err, KX_E_INTERNAL, "npz: motion has T=%d, J=%d", m->T, m->J);
  const uint64_t T = (uint64_t)m->T, J = (uint64_t)m->J;
  const uint64_t rot[4] = {T, J, 3, 3}, pos[3] = {T, J, 3};
  const uint64_t t3[2] = {T, 3}, t4[2] = {T, 4}, t2[2] = {T, 2};
  kx_npz_writer w;
  int rc = -1;
  if (kx_npz_begin(&w, sink, m->opts.compress, err) < 0)
    goto out;
  if (add(&w, "local_rot_mats", "<f4", 4, rot, m->local_rot_mats, 4, err) < 0 ||
      add(&w, "global_rot_mats", "<f4", 4, rot, m->global_rot_mats, 4, err) < 0 ||
      add(&w, "posed_joints", "<f4", 3, pos, m->posed_joints, 4, err) < 0 ||
      add(&w, "root_positions", "<f4", 2, t3, m->root_positions, 4, err) < 0)
    goto out;
  if (m->smooth_root_pos &&
      add(&w, "smooth_root_pos", "<f4", 2, t3, m->smooth_root_pos, 4, err) < 0)
    goto out;
  if (m->foot_contacts && add(&w, "foot_contacts", "|b1", 2, t4, m->foot_contacts, 1, err) < 0)
    goto out;
  if (m->global_root_heading &&
      add(&w, "global_root_heading", "<f4", 2, t2, m->global_root_heading, 4, err) < 0)
    goto out;
  for (int i = 0; i < m->n_extras; i++) {
    const kx_extra_array *x = &m->extras[i];
    const char *descr = extra_descr(x->dtype);
    if (descr == NULL) {
      kx_fail(err, KX_E_INTERNAL, "npz %s: unknown dtype %d", x->name, (int)x->dtype);
      goto out;
    }
    if (kx_npz_add(&w, x->name, descr, x->ndim, x->shape, x->data, x->nbytes, err) < 0)
      goto out;
  }
  rc = kx_npz_end(&w, err);
out:
  kx_npz_release(&w);
  return rc;
}
