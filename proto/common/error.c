/* Error values: a protocol code plus a message that names the field. */
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "common/kx_error.h"
#include "common/utf8.h"

/* Indexed by kx_code; these are the wire names (PROTOCOL.md, "Error codes"). */
static const char *const kx_code_names[KX_CODE_COUNT] = {
    [KX_OK] = "ok",
    [KX_E_BAD_FRAME] = "bad_frame",
    [KX_E_TOO_LARGE] = "too_large",
    [KX_E_BAD_JSON] = "bad_json",
    [KX_E_BAD_REQUEST] = "bad_request",
    [KX_E_UNKNOWN_OP] = "unknown_op",
    [KX_E_UNKNOWN_SKELETON] = "unknown_skeleton",
    [KX_E_BAD_SHAPE] = "bad_shape",
    [KX_E_BAD_DTYPE] = "bad_dtype",
    [KX_E_BAD_VALUES] = "bad_values",
    [KX_E_UNSUPPORTED_FORMAT] = "unsupported_format",
    [KX_E_BAD_PATH] = "bad_path",
    [KX_E_EXISTS] = "exists",
    [KX_E_IO_ERROR] = "io_error",
    [KX_E_UNAUTHORIZED] = "unauthorized",
    [KX_E_BUSY] = "busy",
    [KX_E_SHUTTING_DOWN] = "shutting_down",
    [KX_E_INTERNAL] = "internal",
};

int kx_fail(kx_error *err, kx_code code, const char *fmt, ...) {
  if (err == NULL)
    return -1;
  err->code = code;
  va_list ap;
  va_start(ap, fmt);
  /* vsnprintf truncates and always NUL-terminates; a formatting error leaves "". */
  if (vsnprintf(err->message, sizeof err->message, fmt, ap) < 0)
    err->message[0] = '\0';
  va_end(ap);
  /* Messages go out as JSON strings and must be UTF-8 (PROTOCOL.md, replies): the cut above
   * can split a character, and a message may quote a client's bytes (a path, a name). */
  kx_utf8_sanitize(err->message, strlen(err->message));
  return -1;
}

void kx_error_clear(kx_error *err) {
  if (err == NULL)
    return;
  err->code = KX_OK;
  err->message[0] = '\0';
}

const char *kx_code_name(kx_code code) {
  if ((int)code < 0 || code >= KX_CODE_COUNT)
    return "internal";
  return kx_code_names[code];
}

kx_code kx_code_from_name(const char *name) {
  if (name == NULL)
    return KX_CODE_COUNT;
  for (int i = 0; i < KX_CODE_COUNT; i++)
    if (strcmp(kx_code_names[i], name) == 0)
      return (kx_code)i;
  return KX_CODE_COUNT;
}

kx_quoted kx_quote(const char *in) {
  kx_quoted o;
  size_t n = 0, i = 0;
  for (; in[i] != '\0' && n < 48; i++)
    o.s[n++] = (in[i] >= 0x20 && in[i] < 0x7f && in[i] != '"' && in[i] != '\\') ? in[i] : '?';
  if (in[i] != '\0') {
    memcpy(o.s + n, "...", 3);
    n += 3;
  }
  o.s[n] = '\0';
  return o;
}
