/* TCP address rules; see net.h. */
#include "net.h"

#include <arpa/inet.h>
#include <ctype.h>
#include <netdb.h>
#include <netinet/in.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>

int kx_net_split_host_port(const char *spec, unsigned flags, char *host, size_t host_cap,
                           char *port, size_t port_cap, const char **why) {
  int numeric = (flags & KX_NET_PORT_NUMBER) != 0;
  const char *h = spec, *colon;
  size_t hlen;
  if (spec[0] == '[') {
    const char *close = strchr(spec, ']');
    if (close == NULL || close[1] != ':')
      return *why = "expected [ADDRESS]:PORT", -1;
    h = spec + 1;
    hlen = (size_t)(close - h);
    colon = close + 1;
  } else {
    colon = strrchr(spec, ':');
    if (colon == NULL)
      return *why = "expected HOST:PORT", -1;
    hlen = (size_t)(colon - spec);
    if (memchr(spec, ':', hlen) != NULL)
      return *why = "write IPv6 addresses as [ADDRESS]:PORT", -1;
  }
  const char *p = colon + 1;
  int port_ok = *p != '\0' && strlen(p) < port_cap;
  if (port_ok && numeric) {
    char *end;
    long v = strtol(p, &end, 10);
    port_ok = isdigit((unsigned char)*p) && *end == '\0' && v <= 65535;
  }
  if (hlen == 0 || hlen >= host_cap || !port_ok)
    return *why = numeric ? "expected HOST:PORT with PORT 0-65535" : "expected HOST:PORT", -1;
  memcpy(host, h, hlen);
  host[hlen] = '\0';
  strcpy(port, p);
  return 0;
}

void kx_net_join_host_port(const char *host, const char *port, char *out, size_t cap) {
  int v6 = strchr(host, ':') != NULL;
  snprintf(out, cap, "%s%s%s:%s", v6 ? "[" : "", host, v6 ? "]" : "", port);
}

int kx_net_is_loopback(const struct sockaddr *sa) {
  if (sa->sa_family == AF_INET)
    return (ntohl(((const struct sockaddr_in *)sa)->sin_addr.s_addr) >> 24) == 127;
  if (sa->sa_family == AF_INET6) {
    const struct in6_addr *a = &((const struct sockaddr_in6 *)sa)->sin6_addr;
    return IN6_IS_ADDR_LOOPBACK(a) || (IN6_IS_ADDR_V4MAPPED(a) && a->s6_addr[12] == 127);
  }
  return 0;
}

int kx_net_check_listen_auth(const struct sockaddr *sa, int has_token, int insecure,
                             const char *what, const char *risk, const char *insecure_flag,
                             kx_error *err) {
  if (has_token || insecure || kx_net_is_loopback(sa))
    return 0;
  char addr[KX_NET_ADDR_TEXT];
  return kx_fail(err, KX_E_UNAUTHORIZED,
                 "%s: %s is not a loopback address and the daemon has no token, so anyone who "
                 "can reach it could %s; give --token-file FILE (clients then send that "
                 "token), or %s to listen without one",
                 what, kx_net_ip_text(sa, addr, sizeof addr), risk, insecure_flag);
}

int kx_net_check_tcp_auth(const struct sockaddr *sa, int has_token, int insecure_tcp,
                          const char *what, kx_error *err) {
  return kx_net_check_listen_auth(sa, has_token, insecure_tcp, what, "write files",
                                  "--insecure-tcp", err);
}

const char *kx_net_ip_text(const struct sockaddr *sa, char *out, size_t cap) {
  const void *a = NULL;
  if (sa->sa_family == AF_INET)
    a = &((const struct sockaddr_in *)sa)->sin_addr;
  else if (sa->sa_family == AF_INET6)
    a = &((const struct sockaddr_in6 *)sa)->sin6_addr;
  if (a == NULL || inet_ntop(sa->sa_family, a, out, (socklen_t)cap) == NULL)
    snprintf(out, cap, "?");
  return out;
}

const char *kx_net_addr_text(const struct sockaddr *sa, char *out, size_t cap) {
  char ip[KX_NET_ADDR_TEXT];
  kx_net_ip_text(sa, ip, sizeof ip);
  if (sa->sa_family == AF_INET)
    snprintf(out, cap, "%s:%d", ip, ntohs(((const struct sockaddr_in *)sa)->sin_port));
  else if (sa->sa_family == AF_INET6)
    snprintf(out, cap, "[%s]:%d", ip, ntohs(((const struct sockaddr_in6 *)sa)->sin6_port));
  else
    snprintf(out, cap, "?");
  return out;
}

const char *kx_net_socket_text(int fd, int peer, char *out, size_t cap) {
  struct sockaddr_storage ss = {0}; /* AF_UNSPEC, "?", when the call fails */
  socklen_t len = sizeof ss;
  if (peer)
    getpeername(fd, (struct sockaddr *)&ss, &len);
  else
    getsockname(fd, (struct sockaddr *)&ss, &len);
  return kx_net_addr_text((struct sockaddr *)&ss, out, cap);
}

int kx_net_resolve_listen(const char *flag, const char *spec, int has_token, int insecure,
                          const char *risk, const char *insecure_flag, struct addrinfo **res,
                          kx_error *err) {
  char host[256], port[16];
  const char *why;
  *res = NULL;
  if (kx_net_split_host_port(spec, KX_NET_PORT_NUMBER, host, sizeof host, port, sizeof port, &why) <
      0)
    return kx_fail(err, KX_E_BAD_REQUEST, "%s %s: %s", flag, spec, why);
  struct addrinfo hints = {
      .ai_family = AF_UNSPEC, .ai_socktype = SOCK_STREAM, .ai_flags = AI_PASSIVE | AI_NUMERICSERV};
  int gai = getaddrinfo(host, port, &hints, res);
  if (gai != 0)
    return kx_fail(err, KX_E_IO_ERROR, "%s %s: %s", flag, spec, gai_strerror(gai));
  char what[300];
  snprintf(what, sizeof what, "%s %s", flag, spec);
  for (struct addrinfo *ai = *res; ai != NULL; ai = ai->ai_next)
    if (kx_net_check_listen_auth(ai->ai_addr, has_token, insecure, what, risk, insecure_flag, err) <
        0) {
      freeaddrinfo(*res);
      *res = NULL;
      return -1;
    }
  return 0;
}
