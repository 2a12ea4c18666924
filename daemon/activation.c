/* See activation.h. */
#include "activation.h"

#include <errno.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <systemd/sd-daemon.h>

#include "log.h"
#include "net.h"
#include "tls.h"

/* AF_UNIX, AF_INET or AF_INET6 for a listening stream socket; 0 for anything else. */
static int family_of(int fd) {
  static const int families[] = {AF_UNIX, AF_INET, AF_INET6};
  for (size_t i = 0; i < sizeof families / sizeof families[0]; i++)
    if (sd_is_socket(fd, families[i], SOCK_STREAM, 1) > 0)
      return families[i];
  return 0;
}

int kx_activation_take(kx_error *err) {
  int n = sd_listen_fds(1);
  if (n < 0)
    return kx_fail(err, KX_E_INTERNAL, "socket activation: sd_listen_fds: %s", strerror(-n));
  int n_unix = 0, n_tcp = 0;
  for (int fd = SD_LISTEN_FDS_START; fd < SD_LISTEN_FDS_START + n; fd++) {
    int family = family_of(fd);
    if (family == 0)
      return kx_fail(err, KX_E_BAD_REQUEST,
                     "socket activation: descriptor %d is not a listening stream socket "
                     "(AF_UNIX, AF_INET or AF_INET6); use ListenStream= and Accept=no",
                     fd);
    if (family == AF_UNIX ? ++n_unix > 1 : ++n_tcp > KX_MAX_TCP_LISTENERS)
      return kx_fail(err, KX_E_BAD_REQUEST, "socket activation: more than %d %s sockets passed",
                     family == AF_UNIX ? 1 : KX_MAX_TCP_LISTENERS,
                     family == AF_UNIX ? "Unix" : "TCP");
  }
  return n;
}

int kx_activation_check(const kx_config *cfg, kx_error *err) {
  for (int fd = SD_LISTEN_FDS_START; fd < SD_LISTEN_FDS_START + cfg->n_listen_fds; fd++) {
    if (family_of(fd) == AF_UNIX)
      continue;
    struct sockaddr_storage ss;
    socklen_t len = sizeof ss;
    char what[64];
    snprintf(what, sizeof what, "socket activation: descriptor %d", fd);
    if (getsockname(fd, (struct sockaddr *)&ss, &len) < 0)
      return kx_fail(err, KX_E_IO_ERROR, "%s: getsockname: %s", what, strerror(errno));
    /* the same rule as --tcp: no public address without TLS and a token */
    if (kx_tls_check_listen(cfg, (struct sockaddr *)&ss, what, err) < 0)
      return -1;
  }
  return 0;
}

static void log_unix(uv_pipe_t *p) {
  char name[256];
  size_t len = sizeof name - 1;
  if (uv_pipe_getsockname(p, name, &len) != 0)
    len = 0;
  name[len] = '\0';
  if (len > 0 && name[0] == '\0')
    name[0] = '@'; /* an abstract socket */
  kx_log_info("listening on unix:%s (passed by systemd)", len > 0 ? name : "?");
}

int kx_activation_listen(kx_server *s, uv_connection_cb on_connection, kx_error *err) {
  for (int fd = SD_LISTEN_FDS_START; fd < SD_LISTEN_FDS_START + s->cfg->n_listen_fds; fd++) {
    int family = family_of(fd), rc;
    uv_stream_t *stream;
    if (family == AF_UNIX) {
      if ((rc = uv_pipe_init(s->loop, &s->unix_listener, 0)) != 0)
        return kx_fail(err, KX_E_INTERNAL, "uv_pipe_init: %s", uv_strerror(rc));
      s->unix_listener.data = s;
      s->unix_init = 1; /* unix_bound stays 0: the file is systemd's */
      s->listeners_open++;
      if ((rc = uv_pipe_open(&s->unix_listener, fd)) != 0)
        return kx_fail(err, KX_E_IO_ERROR, "socket activation: descriptor %d: %s", fd,
                       uv_strerror(rc));
      stream = (uv_stream_t *)&s->unix_listener;
    } else {
      uv_tcp_t *t = &s->tcp[s->n_tcp];
      if ((rc = uv_tcp_init(s->loop, t)) != 0)
        return kx_fail(err, KX_E_INTERNAL, "uv_tcp_init: %s", uv_strerror(rc));
      t->data = s;
      s->n_tcp++;
      s->listeners_open++;
      if ((rc = uv_tcp_open(t, fd)) != 0)
        return kx_fail(err, KX_E_IO_ERROR, "socket activation: descriptor %d: %s", fd,
                       uv_strerror(rc));
      stream = (uv_stream_t *)t;
    }
    /* listening already; libuv calls listen() again, with systemd's default Backlog= */
    if ((rc = uv_listen(stream, SOMAXCONN, on_connection)) != 0)
      return kx_fail(err, KX_E_IO_ERROR, "socket activation: descriptor %d: listen: %s", fd,
                     uv_strerror(rc));
    char addr[KX_NET_ADDR_TEXT];
    if (family == AF_UNIX)
      log_unix(&s->unix_listener);
    else
      kx_log_info("listening on tcp:%s (passed by systemd)",
                  kx_net_socket_text(fd, 0, addr, sizeof addr));
  }
  return 0;
}
