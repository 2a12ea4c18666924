/* kimodo-export's side of reaching the daemon: where it listens when no --socket or --tcp
 * is given, connecting with the token, and local failures worded for a person (never a
 * protocol code: those are the daemon's answers). */
#ifndef KX_CLI_CONNECT_H
#define KX_CLI_CONNECT_H

#include <stdint.h>
#include <stdio.h>

#include "kxclient.h"

#define KX_CLI_ENV_SOCKET "KIMODO_EXPORTD_SOCKET"
#define KX_CLI_LOCAL_SOCKET "./kimodo-exportd.sock"
#define KX_CLI_UNIT_SOCKET "/run/kimodo-exportd/kimodo-exportd.sock"

/* The address to use without --socket/--tcp: $KIMODO_EXPORTD_SOCKET when set and not
 * empty (any form kx_cli_take_address takes), else ./kimodo-exportd.sock when it exists,
 * else the systemd unit's socket. */
const char *kx_cli_default_socket(void);

/* An address as $KIMODO_EXPORTD_SOCKET holds it: "unix:PATH" or a plain path sets
 * *socket_path; "tcp:HOST:PORT" sets *tcp; "tls:HOST:PORT" sets *tcp and *tls (and NULLs
 * the other). */
void kx_cli_take_address(const char *address, const char **socket_path, const char **tcp, int *tls);

/* After the flags: without --socket/--tcp the default address, --tcp's tls:/tcp: prefix
 * taken off (tls: sets *tls), and TLS checked against the rest. Returns NULL, or the usage
 * error ("give only one of --socket PATH or --tcp HOST:PORT"). */
const char *kx_cli_where(const char **socket_path, const char **tcp, int *tls,
                         const kx_client_tls *opts);

/* Reads the token file (if any), then connects to socket_path or tcp, over TLS when tls is
 * not NULL. On failure prints "kimodo-export: cannot connect to WHERE: REASON" (with what
 * to check) and returns -1. */
int kx_cli_connect(const char *socket_path, const char *tcp, const kx_client_tls *tls,
                   const char *token_file, int timeout_ms, kx_client **c);

/* "1024", "64K", "16M", "1G": bytes above 0; -1 when not that. */
int kx_cli_parse_bytes(const char *s, uint64_t *out);
/* What every command that reads motion files may inflate in all, without --max-input: the
 * daemon's default --max-payload, which no single push may exceed anyway. */
#define KX_CLI_DEFAULT_MAX_INPUT (UINT64_C(1) << 30)

/* A local failure (a file, the token, the transport): "kimodo-export: MESSAGE". */
void kx_cli_local_error(const kx_error *err);

/* The daemon's error, "error: CODE: MESSAGE", and for `exists` the flag that replaces. */
void kx_cli_daemon_error(const char *code, const char *message);

/* kimodo-export(1) in roff, from the same texts as --help: n sections (title, text). */
void kx_cli_man(FILE *out, const char *usage_main, const char *const *titles,
                const char *const *texts, int n, const char *usage_conn);

#endif
