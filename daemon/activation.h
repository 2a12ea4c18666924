/* Socket activation: listening sockets passed by systemd (a .socket unit, or
 * systemd-socket-activate) replace the unix and tcp settings. */
#ifndef KX_ACTIVATION_H
#define KX_ACTIVATION_H

#include <uv.h>

#include "kxp.h"
#include "server.h"

/* How many sockets systemd passed (sd_listen_fds, which also clears LISTEN_FDS and
 * LISTEN_PID so no child inherits them): 0 when none. Each must be a listening stream
 * socket, AF_UNIX (at most one) or AF_INET/AF_INET6 (at most KX_MAX_TCP_LISTENERS);
 * otherwise -1 with err naming the descriptor. */
int kx_activation_take(kx_error *err);

/* The passed TCP sockets follow the --tcp rule: an address that is not loopback needs a
 * token (or insecure-tcp). Checked at start with the rest of the configuration, before
 * anything is created; -1 with err naming the descriptor and --token-file. */
int kx_activation_check(const kx_config *cfg, kx_error *err);

/* For kx_server_start, in place of binding: opens the s->cfg->n_listen_fds passed sockets
 * as s's listeners (uv_pipe_open, uv_tcp_open) and listens with on_connection. The Unix
 * socket's file belongs to systemd, so s->unix_bound stays 0 and shutdown leaves it.
 * Returns 0, or -1 with err (the handles opened so far close with the server's). */
int kx_activation_listen(kx_server *s, uv_connection_cb on_connection, kx_error *err);

#endif
