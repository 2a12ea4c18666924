/* kimodo-export's help: the usage texts of push, ping and stats (convert has its own, in
 * convert.c), --help and --man written from them, and the usage error. */
#ifndef KX_CLI_USAGE_H
#define KX_CLI_USAGE_H

/* Exit status: a usage or local error, or the daemon answered with an error. */
#define KX_CLI_EXIT_LOCAL 1
#define KX_CLI_EXIT_DAEMON 2

/* `kimodo-export --help`: the commands. */
extern const char kx_cli_usage_main[];

/* push's, ping's or stats's --help on stdout: its usage, its table flags, the connection's. */
void kx_cli_print_usage(const char *cmd);
/* "kimodo-export CMD: MSG" and where to read more, on stderr; returns KX_CLI_EXIT_LOCAL. */
int kx_cli_usage_error(const char *cmd, const char *msg);
/* kimodo-export(1) in roff on stdout, from the same texts as --help. Returns the exit
 * status. */
int kx_cli_print_man(void);

#endif
