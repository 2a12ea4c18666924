/* The daemon's log: one line on stderr per call, written in one piece, so lines from
 * different threads never interleave.
 *
 * When stderr is the journal (systemd sets JOURNAL_STREAM to stderr's device:inode), each
 * line starts with an sd-daemon priority prefix (<3> error, <4> warning, <6> info) and
 * nothing else: journald adds the time and the program name. Otherwise the line is
 * "kimodo-exportd: message", with no time either. kx_log is info. */
#ifndef KX_LOG_H
#define KX_LOG_H

#include <stdarg.h>

typedef enum kx_log_level {
  KX_LOG_ERR = 3, /* syslog's LOG_ERR, LOG_WARNING, LOG_INFO */
  KX_LOG_WARNING = 4,
  KX_LOG_INFO = 6
} kx_log_level;

void kx_vlogp(kx_log_level level, const char *fmt, va_list ap)
    __attribute__((format(printf, 2, 0)));
void kx_logp(kx_log_level level, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

#define kx_log(...) kx_logp(KX_LOG_INFO, __VA_ARGS__)
#define kx_log_info(...) kx_logp(KX_LOG_INFO, __VA_ARGS__)
#define kx_log_warn(...) kx_logp(KX_LOG_WARNING, __VA_ARGS__)
#define kx_log_err(...) kx_logp(KX_LOG_ERR, __VA_ARGS__)

/* 1 when stderr is the journal's stream (JOURNAL_STREAM names stderr's device and inode). */
int kx_log_to_journal(void);

#endif
