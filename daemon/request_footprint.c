/* A request's memory account, from its header alone (see request.h): what admission
 * reserves of --max-inflight before the payload is read. */
#include <string.h>

#include "request.h"
#include "motion/resample.h"

uint64_t kx_request_payload_used(const kx_request *req) {
  uint64_t end = 0;
  for (int i = 0; i < req->n_arrays; i++) {
    const kx_array_desc *a = &req->arrays[i];
    if (a->nbytes > 0 && a->offset + a->nbytes > end)
      end = a->offset + a->nbytes;
  }
  return end;
}

static uint64_t add_sat(uint64_t a, uint64_t b) { return a > UINT64_MAX - b ? UINT64_MAX : a + b; }
static uint64_t mul_sat(uint64_t a, uint64_t b) {
  return b && a > UINT64_MAX / b ? UINT64_MAX : a * b;
}

uint64_t kx_request_footprint(const kx_request *req) {
  if (req->op != KX_OP_EXPORT)
    return 0;
  const int lead = req->batched ? 1 : 0;
  kx_array_view views[KX_MAX_ARRAYS];
  for (int i = 0; i < req->n_arrays; i++) /* one sample's shapes: the batch dimension off */
    views[i] = (kx_array_view){.name = req->arrays[i].name,
                               .dtype = req->arrays[i].dtype,
                               .ndim = req->arrays[i].ndim - lead,
                               .shape = req->arrays[i].shape + lead};
  uint64_t motion = kx_motion_build_bytes(req->skeleton, req->T, req->n_arrays, views);
  /* resampling builds the new frames while the old are held, and exports T' frames; a
   * motion's bytes grow linearly in its frames */
  uint64_t T = req->T;
  const kx_reqopts *ro = &req->reqopts;
  if (ro->resample_fps > 0 && req->T > 0) {
    const uint64_t T2 = (uint64_t)kx_resample_frames((int)req->T, ro->fps, ro->resample_fps);
    motion = add_sat(motion, mul_sat(motion / req->T + 1, T2));
    T = T2 > T ? T2 : T;
  }
  uint64_t job = kx_job_working_bytes(req->formats, req->n_formats, req->B, strlen(req->output), T);
  return add_sat(add_sat(kx_request_payload_used(req), motion), job);
}
