/* Error values shared by every part of the project: a wire code (PROTOCOL.md, "Error
 * codes") plus a message that names the field, file or array at fault. The engine, the
 * protocol code, the daemon and the client all return failures as these. */
#ifndef KX_ERROR_H
#define KX_ERROR_H

typedef enum kx_code {
  KX_OK = 0,
  KX_E_BAD_FRAME,
  KX_E_TOO_LARGE,
  KX_E_BAD_JSON,
  KX_E_BAD_REQUEST,
  KX_E_UNKNOWN_OP,
  KX_E_UNKNOWN_SKELETON,
  KX_E_BAD_SHAPE,
  KX_E_BAD_DTYPE,
  KX_E_BAD_VALUES,
  KX_E_UNSUPPORTED_FORMAT,
  KX_E_BAD_PATH,
  KX_E_EXISTS,
  KX_E_IO_ERROR,
  KX_E_UNAUTHORIZED,
  KX_E_BUSY,
  KX_E_SHUTTING_DOWN,
  KX_E_INTERNAL,
  KX_CODE_COUNT
} kx_code;

typedef struct kx_error {
  kx_code code;
  char message[384];
} kx_error;

/* Sets *err (when not NULL) and returns -1, so callers can `return kx_fail(...)`. The
 * message is cut to fit and always valid UTF-8. */
int kx_fail(kx_error *err, kx_code code, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
void kx_error_clear(kx_error *err);
/* "bad_shape", ...; "internal" for out-of-range values. */
const char *kx_code_name(kx_code code);
/* Reverse lookup; returns KX_CODE_COUNT when unknown. */
kx_code kx_code_from_name(const char *name);

/* A client's string made safe to quote in a message: printable ASCII without quotes or
 * backslashes ('?' for anything else), at most 48 bytes and "..." when cut. */
typedef struct kx_quoted {
  char s[56];
} kx_quoted;
kx_quoted kx_quote(const char *in);

#endif
