/* See log.h. */
#include "log.h"

#include "common/escape.h"

#include <cjson/cJSON.h>
#include <inttypes.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

const char *const kx_log_level_names[] = {"error", "warn", "info", "debug", NULL};
static const kx_log_level level_of_index[] = {KX_LOG_ERR, KX_LOG_WARNING, KX_LOG_INFO,
                                              KX_LOG_DEBUG};

static atomic_int log_max = KX_LOG_INFO;
static atomic_int log_json = 0;

void kx_log_configure(int level_index, int json) {
  if (level_index >= 0 && level_index < 4)
    atomic_store(&log_max, (int)level_of_index[level_index]);
  atomic_store(&log_json, json != 0);
}

int kx_log_enabled(kx_log_level level) { return (int)level <= atomic_load(&log_max); }

/* Checked on every line rather than once into a global: a getenv and an fstat are cheap next
 * to the write, and the answer follows stderr if it is ever redirected. */
int kx_log_to_journal(void) {
  const char *js = getenv("JOURNAL_STREAM");
  uintmax_t dev, ino;
  struct stat st;
  if (js == NULL || sscanf(js, "%ju:%ju", &dev, &ino) != 2 || fstat(STDERR_FILENO, &st) < 0)
    return 0;
  return (uintmax_t)st.st_dev == dev && (uintmax_t)st.st_ino == ino;
}

static const char *level_name(kx_log_level level) {
  for (int i = 0; i < 4; i++)
    if (level_of_index[i] == level)
      return kx_log_level_names[i];
  return "info";
}

#define LINE_MAX_BYTES 4096

/* The line is built first and written with one fwrite, so a reader of the pipe (journald,
 * a test) never sees half of it; a longer one is cut with "...". */
static void write_line(kx_log_level level, const char *raw) {
  char line[LINE_MAX_BYTES], body[LINE_MAX_BYTES];
  kx_escape_controls(raw, body, sizeof body);
  int n = kx_log_to_journal()      ? snprintf(line, sizeof line, "<%d>", (int)level)
          : atomic_load(&log_json) ? 0
                                   : snprintf(line, sizeof line, "kimodo-exportd: ");
  size_t len = (size_t)n + strlen(body);
  if (len > sizeof line - 2) {
    len = sizeof line - 2;
    memcpy(line + n, body, len - (size_t)n - 3);
    memcpy(line + len - 3, "...", 3);
  } else {
    memcpy(line + n, body, strlen(body));
  }
  line[len++] = '\n';
  fwrite(line, 1, len, stderr); /* stdio locks the stream for the call */
}

/* JSON: {"ts", "level", "msg", fields...}; a cut line would not parse, so a long message
 * is cut before it is encoded. */
static void write_json(kx_log_level level, const char *msg, const kx_log_field *f, int n) {
  char ts[40], msgcut[2048];
  struct timespec now;
  struct tm tm;
  clock_gettime(CLOCK_REALTIME, &now);
  gmtime_r(&now.tv_sec, &tm);
  size_t k = strftime(ts, sizeof ts, "%Y-%m-%dT%H:%M:%S", &tm);
  snprintf(ts + k, sizeof ts - k, ".%03ldZ", now.tv_nsec / 1000000);
  snprintf(msgcut, sizeof msgcut, "%s", msg);
  cJSON *o = cJSON_CreateObject();
  int ok = o != NULL && cJSON_AddStringToObject(o, "ts", ts) != NULL &&
           cJSON_AddStringToObject(o, "level", level_name(level)) != NULL &&
           cJSON_AddStringToObject(o, "msg", msgcut) != NULL;
  for (int i = 0; ok && i < n; i++) {
    if (f[i].kind == 0) {
      snprintf(msgcut, sizeof msgcut, "%s", f[i].str);
      ok = cJSON_AddStringToObject(o, f[i].key, msgcut) != NULL;
    } else if (f[i].kind == 1) {
      ok = cJSON_AddNumberToObject(o, f[i].key, f[i].num) != NULL;
    }
  }
  char *text = ok ? cJSON_PrintUnformatted(o) : NULL;
  cJSON_Delete(o);
  write_line(level, text != NULL ? text : "{\"level\":\"error\",\"msg\":\"out of memory\"}");
  cJSON_free(text);
}

/* key=value, the value in double quotes (with \" and \\) when it is empty or holds a
 * blank, a quote, a backslash or '='. */
static size_t put_text_field(char *out, size_t cap, const kx_log_field *f) {
  if (f->kind == 2 || cap < 2)
    return 0;
  if (f->kind == 1) {
    double v = f->num;
    int whole = v == (double)(int64_t)v && v > -9e15 && v < 9e15;
    int m = whole ? snprintf(out, cap, " %s=%" PRId64, f->key, (int64_t)v)
                  : snprintf(out, cap, " %s=%.3f", f->key, v);
    return m < 0 ? 0 : (size_t)m < cap ? (size_t)m : cap - 1;
  }
  const char *s = f->str;
  int quote = *s == '\0' || strpbrk(s, " \t\"\\=") != NULL;
  size_t len = (size_t)snprintf(out, cap, " %s=%s", f->key, quote ? "\"" : "");
  for (; *s != '\0' && len + 3 < cap; s++) {
    if (*s == '"' || *s == '\\')
      out[len++] = '\\';
    out[len++] = *s; /* controls: escaped for the whole line (write_line) */
  }
  if (quote && len + 1 < cap)
    out[len++] = '"';
  out[len < cap ? len : cap - 1] = '\0';
  return len < cap ? len : cap - 1;
}

void kx_log_event(kx_log_level level, const char *msg, const kx_log_field *fields, int n) {
  if (!kx_log_enabled(level))
    return;
  if (atomic_load(&log_json)) {
    write_json(level, msg, fields, n);
    return;
  }
  char body[LINE_MAX_BYTES];
  size_t len = (size_t)snprintf(body, sizeof body, "%s", msg);
  if (len >= sizeof body)
    len = sizeof body - 1;
  for (int i = 0; i < n; i++) len += put_text_field(body + len, sizeof body - len, &fields[i]);
  write_line(level, body);
}

void kx_vlogp(kx_log_level level, const char *fmt, va_list ap) {
  if (!kx_log_enabled(level))
    return;
  char body[2048];
  vsnprintf(body, sizeof body, fmt, ap);
  if (atomic_load(&log_json))
    write_json(level, body, NULL, 0);
  else
    write_line(level, body);
}

void kx_logp(kx_log_level level, const char *fmt, ...) {
  va_list ap;
  va_start(ap, fmt);
  kx_vlogp(level, fmt, ap);
  va_end(ap);
}
