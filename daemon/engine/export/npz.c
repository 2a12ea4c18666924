/* The Kimodo NPZ: the motion's arrays as float32 (foot_contacts bool), in Kimodo's key
 * order, then pass-through extras in request order. The motion's buffers go to the zip
 * writer as they are: they are already little-endian float32 in C order. */
#include "export/formats.h"
#include "export/npz_writer.h"

_Static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
               "npz.c writes host float buffers as '<f4'");

int kx_export_npz(const kx_motion *m, const kx_option_set *o, kx_sink *sink, kx_error *err) {
  if (m->T < 1 || m->J < 1)
    return kx_fail(err, KX_E_INTERNAL, "npz: motion has T=%d, J=%d", m->T, m->J);
  const uint64_t T = (uint64_t)m->T, J = (uint64_t)m->J;
  const uint64_t rot[4] = {T, J, 3, 3}, pos[3] = {T, J, 3};
  const uint64_t cw = (uint64_t)kx_motion_contacts_width(m);
  const uint64_t t3[2] = {T, 3}, tc[2] = {T, cw}, t2[2] = {T, 2};
  /* byte sizes of the motion's buffers (kx_npz_add checks each against its shape) */
  const size_t f4 = sizeof(float), nrot = (size_t)(T * J * 9) * f4, npos = (size_t)(T * J * 3) * f4,
               nt3 = (size_t)(T * 3) * f4;
  kx_npz_writer w;
  int rc = -1;
  if (kx_npz_begin(&w, sink, kx_options_bool(o, "compress"), err) < 0)
    goto out;
  w.data_stable = 1; /* the motion's arrays: the caller flushes the sink before freeing it */
  if (kx_npz_add(&w, "local_rot_mats", "<f4", 4, rot, m->local_rot_mats, nrot, err) < 0 ||
      kx_npz_add(&w, "global_rot_mats", "<f4", 4, rot, m->global_rot_mats, nrot, err) < 0 ||
      kx_npz_add(&w, "posed_joints", "<f4", 3, pos, m->posed_joints, npos, err) < 0 ||
      kx_npz_add(&w, "root_positions", "<f4", 2, t3, m->root_positions, nt3, err) < 0)
    goto out;
  if (m->smooth_root_pos &&
      kx_npz_add(&w, "smooth_root_pos", "<f4", 2, t3, m->smooth_root_pos, nt3, err) < 0)
    goto out;
  if (m->foot_contacts &&
      kx_npz_add(&w, "foot_contacts", "|b1", 2, tc, m->foot_contacts, (size_t)(T * cw), err) < 0)
    goto out;
  if (m->global_root_heading && kx_npz_add(&w, "global_root_heading", "<f4", 2, t2,
                                           m->global_root_heading, (size_t)(T * 2) * f4, err) < 0)
    goto out;
  for (int i = 0; i < m->n_extras; i++) {
    const kx_extra_array *x = &m->extras[i];
    const char *descr = kx_dtype_name(x->dtype); /* "<f4" "|b1" "|u1", as numpy names them */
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
