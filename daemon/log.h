/* The daemon's log: one line on stderr per call, written in one piece, so lines from
 * different threads never interleave.
 *
 * Text (the default): "kimodo-exportd: message key=value ...", with no time. JSON
 * (--log-format json): one object per line, {"ts", "level", "msg", and the event's fields
 * as keys}, for log shippers. When stderr is the journal (systemd sets JOURNAL_STREAM to
 * stderr's device:inode), each line starts with an sd-daemon priority prefix (<3> error,
 * <4> warning, <6> info, <7> debug) instead of the program name: journald adds the time
 * and the name. Messages less severe than --log-level are not written. kx_log is info. */
#ifndef KX_LOG_H
#define KX_LOG_H

#include <stdarg.h>

typedef enum kx_log_level {
  KX_LOG_ERR = 3, /* syslog's LOG_ERR, LOG_WARNING, LOG_INFO, LOG_DEBUG */
  KX_LOG_WARNING = 4,
  KX_LOG_INFO = 6,
  KX_LOG_DEBUG = 7
} kx_log_level;

/* --log-level's names, least to most verbose, NULL-terminated: error warn info debug. */
extern const char *const kx_log_level_names[];

/* level_index: into kx_log_level_names; json: 1 for --log-format json. Any thread. */
void kx_log_configure(int level_index, int json);
/* 1 when a message at level is written. */
int kx_log_enabled(kx_log_level level);

void kx_vlogp(kx_log_level level, const char *fmt, va_list ap)
    __attribute__((format(printf, 2, 0)));
void kx_logp(kx_log_level level, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

#define kx_log(...) kx_logp(KX_LOG_INFO, __VA_ARGS__)
#define kx_log_info(...) kx_logp(KX_LOG_INFO, __VA_ARGS__)
#define kx_log_warn(...) kx_logp(KX_LOG_WARNING, __VA_ARGS__)
#define kx_log_err(...) kx_logp(KX_LOG_ERR, __VA_ARGS__)
#define kx_log_debug(...) kx_logp(KX_LOG_DEBUG, __VA_ARGS__)

/* One field of a structured event: a string, a number, or nothing (left out). */
typedef struct kx_log_field {
  const char *key;
  const char *str;
  double num;
  int kind; /* 0 string, 1 number, 2 left out */
} kx_log_field;
/* a NULL string leaves the field out */
#define KX_LOG_STR(k, v) ((kx_log_field){(k), (v), 0, (v) == NULL ? 2 : 0})
#define KX_LOG_NUM(k, v) ((kx_log_field){(k), NULL, (double)(v), 1})

/* A message with fields: "msg k=v k2=\"v 2\"" as text, keys of the object as JSON. */
void kx_log_event(kx_log_level level, const char *msg, const kx_log_field *fields, int n);

/* 1 when stderr is the journal's stream (JOURNAL_STREAM names stderr's device and inode). */
int kx_log_to_journal(void);

#endif
