/* The header's strings: every one, keys included, UTF-8 and free of \u0000; see
 * kx_request_check_strings. */
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "request_parts.h"
#include "common/utf8.h"

/* Every string of the header, keys included, must be UTF-8 and free of \u0000. cJSON
 * checks neither: it copies raw bytes as they come, and decodes \u0000 to a NUL byte that
 * would silently cut the string (and could make "output\u0000x" match "output"); a reply
 * echoing such an id would not be UTF-8. So the header text is scanned once, after cJSON
 * has accepted it as JSON, and the error names the key the string belongs to. */

#define KX_SCAN_DEPTH 8 /* levels named in messages; deeper ones are shown as "..." */

typedef struct scan_level {
  int is_object;
  uint64_t index;  /* arrays: the element being read */
  const char *key; /* objects: the current key's raw text (NULL before the first) */
  size_t key_len;
} scan_level;

/* The path of the value being read ("arrays.posed_joints.dtype", "formats[1]"), keys
 * printed as printable ASCII ('?' for anything else, raw escapes included), bounded. */
static void scan_path(char *buf, size_t cap, const scan_level *lv, int depth, int key) {
  size_t n = 0;
  int shown = depth < KX_SCAN_DEPTH ? depth : KX_SCAN_DEPTH;
  buf[0] = '\0';
  for (int d = 0; d < shown && n + 1 < cap; d++) {
    if (key && d == depth - 1)
      break; /* a key: the path of the object holding it */
    if (lv[d].is_object) {
      if (lv[d].key == NULL)
        break;
      if (n > 0 && n + 1 < cap)
        buf[n++] = '.';
      for (size_t i = 0; i < lv[d].key_len && n + 4 < cap; i++) {
        if (i == 40) {
          memcpy(buf + n, "...", 3);
          n += 3;
          break;
        }
        char c = lv[d].key[i];
        buf[n++] = (c >= 0x20 && c < 0x7f && c != '"' && c != '\\') ? c : '?';
      }
    } else {
      int w = snprintf(buf + n, cap - n, "[%" PRIu64 "]", lv[d].index);
      if (w < 0 || (size_t)w >= cap - n)
        break;
      n += (size_t)w;
    }
    buf[n] = '\0';
  }
  if (depth > KX_SCAN_DEPTH && n + 4 < cap) {
    memcpy(buf + n, "...", 4); /* "x[0][0]..." */
    n += 3;
  }
  if (n == 0)
    snprintf(buf, cap, "header");
}

static int string_error(const scan_level *lv, int depth, int key, size_t at, int nul,
                        kx_error *err) {
  char path[160];
  scan_path(path, sizeof path, lv, depth, key);
  if (nul)
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "%s: %s\\u0000 at byte %zu of the header (strings may not hold NUL)", path,
                   key ? "a key holds " : "", at);
  return kx_fail(err, KX_E_BAD_REQUEST, "%s: %snot valid UTF-8 at byte %zu of the header", path,
                 key ? "a key is " : "", at);
}

/* Scans text that cJSON has parsed (so strings close, escapes are complete, brackets
 * match). It also refuses what cJSON lets through but JSON forbids (bad_json): a control
 * character inside a string (JSON needs \uXXXX there), and one between tokens that is not
 * JSON whitespace (cJSON skips every byte up to 0x20). */
int kx_request_check_strings(const char *s, size_t len, kx_error *err) {
  scan_level lv[KX_SCAN_DEPTH];
  int depth = 0, want_key = 0;
  const uint8_t *u = (const uint8_t *)s;
  for (size_t i = 0; i < len; i++) {
    switch (s[i]) {
    case '{':
    case '[':
      if (depth < KX_SCAN_DEPTH)
        lv[depth] = (scan_level){.is_object = s[i] == '{'};
      depth++;
      want_key = s[i] == '{';
      break;
    case '}':
    case ']':
      depth--;
      want_key = 0;
      break;
    case ',':
      if (depth >= 1 && depth <= KX_SCAN_DEPTH) {
        want_key = lv[depth - 1].is_object;
        if (!want_key)
          lv[depth - 1].index++;
      }
      break;
    case '"': {
      int key = want_key;
      size_t start = ++i;
      while (i < len && s[i] != '"') {
        if (s[i] == '\\') {
          if (i + 5 < len && s[i + 1] == 'u' && memcmp(s + i + 2, "0000", 4) == 0)
            return string_error(lv, depth, key, i, 1, err);
          i += 2; /* the escaped character; \uXXXX's digits are ASCII and pass below */
        } else if (u[i] < 0x20) {
          char path[160];
          scan_path(path, sizeof path, lv, depth, key);
          return kx_fail(err, KX_E_BAD_JSON,
                         "%s: %sraw control character 0x%02x at byte %zu of the header (JSON "
                         "strings need \\u%04x)",
                         path, key ? "a key holds a " : "", (unsigned)u[i], i, (unsigned)u[i]);
        } else if (u[i] < 0x80) {
          i++;
        } else {
          size_t k = kx_utf8_seq_len(u + i, len - i);
          if (k == 0)
            return string_error(lv, depth, key, i, 0, err);
          i += k;
        }
      }
      if (key && depth >= 1 && depth <= KX_SCAN_DEPTH) {
        lv[depth - 1].key = s + start;
        lv[depth - 1].key_len = i - start;
      }
      want_key = 0;
      break;
    }
    default:
      if ((unsigned char)s[i] < 0x20 && s[i] != '\t' && s[i] != '\n' && s[i] != '\r')
        return kx_fail(err, KX_E_BAD_JSON,
                       "header: control character 0x%02x at byte %zu is not JSON whitespace",
                       (unsigned)(unsigned char)s[i], i);
      break;
    }
  }
  return 0;
}
