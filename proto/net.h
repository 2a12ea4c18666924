/* TCP address rules shared by the daemon and the client: "HOST:PORT" and "[ADDRESS]:PORT"
 * specs, the loopback rule for listening without a token, and addresses as text for
 * messages and log lines. No sockets are opened here. */
#ifndef KX_NET_H
#define KX_NET_H

#include <stddef.h>

#include "kxp.h"

struct sockaddr;

/* Room for any address kx_net_addr_text writes: "[" IPv6 "]:65535" and the NUL. */
#define KX_NET_ADDR_TEXT 56

/* kx_net_split_host_port: PORT must be decimal digits, 0 to 65535. Without it PORT is any
 * non-empty name getaddrinfo takes (a service name such as "http"). */
#define KX_NET_PORT_NUMBER 1u

/* Splits "HOST:PORT", or "[ADDRESS]:PORT" for an IPv6 literal, into NUL-terminated host
 * (without the brackets) and port. HOST is not empty and holds no ':' unless bracketed.
 * Returns 0, or -1 with *why set to what was expected ("expected HOST:PORT", ...), a static
 * string for the caller's message, which names the setting and the spec. */
int kx_net_split_host_port(const char *spec, unsigned flags, char *host, size_t host_cap,
                           char *port, size_t port_cap, const char **why);

/* "HOST:PORT", or "[HOST]:PORT" when host holds a ':' (an IPv6 literal), into out. */
void kx_net_join_host_port(const char *host, const char *port, char *out, size_t cap);

/* 1 for 127.0.0.0/8, ::1 and IPv4-mapped 127.0.0.0/8; 0 for anything else. */
int kx_net_is_loopback(const struct sockaddr *sa);

/* TCP without a token only on loopback: fails (unauthorized, naming --token-file and
 * --insecure-tcp) when sa is not a loopback address, there is no token and insecure_tcp is
 * 0. `what` names the listener in the message (the --tcp value, or a socket passed by
 * systemd). Returns 0 or -1. */
int kx_net_check_tcp_auth(const struct sockaddr *sa, int has_token, int insecure_tcp,
                          const char *what, kx_error *err);

/* The IP address of sa ("127.0.0.1", "::1"), or "?" for a family other than AF_INET and
 * AF_INET6. Returns out. */
const char *kx_net_ip_text(const struct sockaddr *sa, char *out, size_t cap);
/* sa with its port ("127.0.0.1:7341", "[::1]:7341"), or "?" as above. Returns out. */
const char *kx_net_addr_text(const struct sockaddr *sa, char *out, size_t cap);
/* The local (peer 0) or remote (peer 1) address of the socket fd, as kx_net_addr_text
 * writes it; "?" when the socket has none that is IPv4 or IPv6. Returns out. */
const char *kx_net_socket_text(int fd, int peer, char *out, size_t cap);

#endif
