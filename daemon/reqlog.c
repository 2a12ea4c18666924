/* One log line per request, at info, and its metrics; connections opened and closed at
 * debug. A request ends once: its reply is set, or its connection drops it unanswered. */
#include <stdio.h>
#include <string.h>

#include "conn_internal.h"
#include "export/formats.h"
#include "log.h"
#include "metrics.h"

static int metrics_op(const kx_slot *s) {
  if (!s->req.op_known)
    return KX_MOP_OTHER;
  return s->req.op == KX_OP_EXPORT ? KX_MOP_EXPORT
         : s->req.op == KX_OP_PING ? KX_MOP_PING
                                   : KX_MOP_STATS;
}

static const char *op_text(const kx_slot *s) { return kx_metrics_op_name(metrics_op(s)); }

/* The result: ok, an error code, or dropped (no reply: the connection closed first; an
 * export that had run keeps its own result). */
static int result_of(const kx_slot *s, const char **message) {
  *message = NULL;
  if (s->failed || (s->ran && s->rc != 0)) {
    *message = s->err.message;
    return (int)s->err.code;
  }
  if (s->ran || s->buf != NULL)
    return KX_OK;
  return KX_RESULT_DROPPED;
}

/* The formats of an export whose header was accepted (written, or to be written): the
 * rows its header resolved to; none for a refused header. */
static int formats_of(const kx_slot *s, const kx_format_desc *const **out) {
  *out = s->req.formats;
  if (!s->req.op_known || s->req.op != KX_OP_EXPORT || s->req.B == 0)
    return 0;
  return s->req.n_formats;
}

void kx_reqlog_finish(kx_slot *s) {
  if (s->finished)
    return;
  s->finished = 1;
  kx_conn *c = s->conn;
  kx_metrics *m = c->set->metrics;
  double ms = (double)(uv_hrtime() - s->t_header) / 1e6;
  const char *message;
  int result = result_of(s, &message);
  const kx_format_desc *const *fmts;
  int nf = formats_of(s, &fmts);
  if (m != NULL) {
    kx_metrics_request(m, metrics_op(s), result, fmts, nf, ms / 1e3);
    m->inflight_requests--;
  }
  if (!kx_log_enabled(KX_LOG_INFO))
    return;

  const kx_request *r = &s->req;
  int export = r->op_known && r->op == KX_OP_EXPORT;
  char formats[KX_MAX_FORMATS * (KX_FORMAT_NAME_MAX + 1) + 1] = "";
  size_t len = 0;
  for (int i = 0; i < nf; i++)
    len +=
        (size_t)snprintf(formats + len, sizeof formats - len, "%s%s", i ? "," : "", fmts[i]->name);
  const char *result_name = kx_metrics_result_name(result);
  int answered = s->buf != NULL;
  kx_log_field f[] = {
      KX_LOG_NUM("conn", c->id),
      KX_LOG_STR("peer", c->peer),
      KX_LOG_STR("client_cert",
                 c->client_cert[0] ? c->client_cert : NULL), /* --tls-client-ca: who it was */
      KX_LOG_STR("op", op_text(s)),
      KX_LOG_STR("id", r->has_id ? r->id : NULL),
      KX_LOG_STR("stem", export && r->output[0] != '\0' ? r->output : NULL),
      KX_LOG_STR("formats", formats[0] != '\0' ? formats : NULL),
      r->B > 0 ? KX_LOG_NUM("samples", r->B) : KX_LOG_STR("samples", NULL),
      r->T > 0 ? KX_LOG_NUM("frames", r->T) : KX_LOG_STR("frames", NULL),
      KX_LOG_NUM("bytes_in", s->bytes_in),
      KX_LOG_NUM("bytes_out", answered ? s->len : 0),
      KX_LOG_NUM("ms", ms),
      KX_LOG_STR("result", result_name),
      KX_LOG_STR("error", message),
      KX_LOG_STR("reply", answered ? NULL : "dropped"),
  };
  kx_log_event(KX_LOG_INFO, "request", f, (int)(sizeof f / sizeof f[0]));
}

void kx_reqlog_conn(kx_conn *c, int opened) {
  kx_metrics *m = c->set->metrics;
  if (m != NULL && opened)
    m->connections_opened++;
  if (!kx_log_enabled(KX_LOG_DEBUG))
    return;
  kx_log_field f[] = {
      KX_LOG_NUM("conn", c->id),
      KX_LOG_STR("peer", c->peer),
      opened ? KX_LOG_STR("bytes_in", NULL) : KX_LOG_NUM("bytes_in", c->bytes_read),
      opened ? KX_LOG_STR("bytes_out", NULL) : KX_LOG_NUM("bytes_out", c->bytes_queued),
  };
  kx_log_event(KX_LOG_DEBUG, opened ? "connection opened" : "connection closed", f,
               (int)(sizeof f / sizeof f[0]));
}
