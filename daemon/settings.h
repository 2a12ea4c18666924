/* The daemon's settings: one table (settings.c) gives each setting's flag, config-file key,
 * parser, range, default and help, so --help, the man page, the flags and the file cannot
 * disagree.
 *
 * A setting is read from, in order: its default, the --config file (key = value, keys are
 * the flag names without "--"), then the command line; the last one wins. The file is
 * strict: an unknown key, a bad value or a key given twice is an error naming FILE:LINE and
 * the key. SIGHUP rebuilds the whole configuration the same way; kx_config_apply then takes
 * over the settings that can change while running and keeps the others until a restart. */
#ifndef KX_SETTINGS_H
#define KX_SETTINGS_H

#include <stdio.h>

#include "config.h"
#include "kxp.h"

/* Strings read from a config file, owned by the kx_config that points into them. */
typedef struct kx_strs kx_strs;
void kx_strs_free(kx_strs *s);

/* The command line, parsed once; its settings are applied over the file's at every load. */
typedef struct kx_cmdline {
  int n;
  struct kx_cmd_setting {
    int opt;               /* index in the settings table */
    const char *value;     /* points into argv */
  } * set;                 /* in the order given */
  const char *config_path; /* --config FILE, or NULL */
  int check_config;        /* --check-config */
} kx_cmdline;

/* Parses argv, checking every value as it comes. Returns 0 (run), 1 when --help, --man or
 * --version has been printed (exit 0), or -1 after logging why the command line is refused. */
int kx_cmdline_parse(kx_cmdline *cl, int argc, char **argv);
void kx_cmdline_free(kx_cmdline *cl);

/* Builds *cfg: defaults, the --config file, the flags, then reads the token file. *strs
 * receives the file's strings (free with kx_strs_free once cfg is no longer used, also on
 * failure). Returns 0, or -1 with err naming FILE:LINE and the key, or the flag. */
int kx_config_load(const kx_cmdline *cl, kx_config *cfg, kx_strs **strs, kx_error *err);

/* What --check-config adds to kx_config_load, without binding or creating anything: the
 * output root is a writable folder (or can be created), the Unix socket's folder exists,
 * the TCP address resolves, and something is listened on. Returns 0 or -1 with err. */
int kx_config_check(const kx_config *cfg, kx_error *err);

/* Writes the settings of cfg as a config file (what --check-config prints). */
void kx_config_print(FILE *out, const kx_config *cfg);

/* SIGHUP, on the loop thread: copies from next into cur the settings that can change while
 * running, logs each change, and logs each other changed setting as needing a restart
 * (cur keeps it). Removing the token also needs a restart, so a daemon that refused a
 * public TCP address without a token cannot lose it while running. cur's strings move to
 * *next_strs, which then replaces *cur_strs (*next_strs is set to NULL). Returns the number
 * of settings changed. */
int kx_config_apply(kx_config *cur, kx_strs **cur_strs, const kx_config *next, kx_strs **next_strs);

/* The --help text (man = 0) or the same as a man page in roff (man = 1). */
void kx_settings_help(FILE *out, int man);

#endif
