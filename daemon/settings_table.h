/* The settings table (settings.c) and what reads it: the command line and the config file
 * (settings_load.c), --check-config (settings_check.c) and --help/--man (settings_help.c).
 * Each setting has one entry: its flag and config-file key, parser, range, default and
 * help. Only those files include this header. */
#ifndef KX_SETTINGS_TABLE_H
#define KX_SETTINGS_TABLE_H

#include <stddef.h>
#include <stdint.h>

#include "config.h"
#include "settings.h"

typedef enum {
  K_PATH,    /* a non-empty string */
  K_STRING,  /* a string; empty means none (NULL) */
  K_TCP,     /* HOST:PORT or [V6]:PORT; empty means none */
  K_TOKEN,   /* a token file's path; empty means none; the file is read after loading */
  K_MODE,    /* octal permissions */
  K_COUNT,   /* int: decimal digits only */
  K_SIZE,    /* uint64_t: decimal digits, optional K/M/G (binary) suffix */
  K_SIZE32,  /* uint32_t, same syntax */
  K_SECONDS, /* double, 0 to 86400 */
  K_BOOL,    /* int 0/1: yes no true false on off 1 0 */
  K_CHOICE   /* int: the index of one of `choices` */
} kx_setting_kind;

#define KX_SETTING_LIVE 1u /* SIGHUP applies a new value while running */
/* SIGHUP can change the value but not turn the setting on or off (TLS on the listeners) */
#define KX_SETTING_KEEP_PRESENCE 2u

typedef struct kx_setting {
  const char *name; /* the flag without "--" and the config-file key */
  const char *arg;  /* what the value is called in --help; NULL for yes/no settings */
  kx_setting_kind kind;
  unsigned flags;
  size_t off;         /* of the field in kx_config */
  uint64_t lo, hi;    /* K_COUNT, K_SIZE, K_SIZE32; K_SECONDS: lo 1 refuses 0 */
  const char *expect; /* why a value was refused: "expected ..." */
  const char *help;
  const char *const *choices; /* K_CHOICE: NULL-terminated */
} kx_setting;

#define KX_N_SETTINGS 33 /* entries of kx_settings, checked in settings.c */
extern const kx_setting kx_settings[];

/* Command-line-only actions. */
typedef struct kx_action {
  const char *name, *arg, *help;
} kx_action;

enum { KX_A_CONFIG, KX_A_CHECK_CONFIG, KX_A_HELP, KX_A_MAN, KX_A_VERSION, KX_N_ACTIONS };
extern const kx_action kx_actions[KX_N_ACTIONS];

/* Every setting at its default. */
void kx_config_defaults(kx_config *cfg);
/* o's field in cfg. */
void *kx_settings_field(kx_config *cfg, const kx_setting *o);
const void *kx_settings_cfield(const kx_config *cfg, const kx_setting *o);
/* Parses v (which outlives cfg) into o's field. Returns 0, or -1 when v is refused (o->expect
 * says why). */
int kx_settings_parse(const kx_setting *o, const char *v, kx_config *cfg);
/* The value of o in cfg as it is written in a config file. */
void kx_settings_format(char *buf, size_t cap, const kx_setting *o, const kx_config *cfg);
int kx_settings_same(const kx_setting *o, const kx_config *a, const kx_config *b);
/* A string setting (a path, the TCP spec, the token file). */
int kx_settings_is_string(const kx_setting *o);

/* The strings a kx_config points into: one list node per string. */
struct kx_strs {
  struct kx_strs *next;
  char s[];
};
/* A copy of s on *list; NULL when out of memory. */
const char *kx_strs_dup(kx_strs **list, const char *s);

#endif
