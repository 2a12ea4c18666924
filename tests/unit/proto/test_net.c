/* proto/net.c: HOST:PORT specs, the loopback rule and addresses as text. */
#include <arpa/inet.h>
#include <netinet/in.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cmocka.h>

#include "net.h"

static void test_split(void **state) {
  (void)state;
  char host[64], port[16];
  const char *why = NULL;
  assert_int_equal(kx_net_split_host_port("127.0.0.1:7341", KX_NET_PORT_NUMBER, host, sizeof host,
                                          port, sizeof port, &why),
                   0);
  assert_string_equal(host, "127.0.0.1");
  assert_string_equal(port, "7341");
  assert_int_equal(kx_net_split_host_port("[::1]:0", KX_NET_PORT_NUMBER, host, sizeof host, port,
                                          sizeof port, &why),
                   0);
  assert_string_equal(host, "::1");
  assert_string_equal(port, "0");
  /* a service name only without KX_NET_PORT_NUMBER */
  assert_int_equal(
      kx_net_split_host_port("localhost:http", 0, host, sizeof host, port, sizeof port, &why), 0);
  assert_string_equal(port, "http");
  assert_int_equal(kx_net_split_host_port("localhost:http", KX_NET_PORT_NUMBER, host, sizeof host,
                                          port, sizeof port, &why),
                   -1);
  assert_string_equal(why, "expected HOST:PORT with PORT 0-65535");

  static const struct {
    const char *spec, *why;
  } bad[] = {
      {"localhost", "expected HOST:PORT"},
      {"[::1]7341", "expected [ADDRESS]:PORT"},
      {"[::1", "expected [ADDRESS]:PORT"},
      {"::1:7341", "write IPv6 addresses as [ADDRESS]:PORT"},
      {":7341", "expected HOST:PORT with PORT 0-65535"},
      {"[]:7341", "expected HOST:PORT with PORT 0-65535"},
      {"host:", "expected HOST:PORT with PORT 0-65535"},
      {"host:65536", "expected HOST:PORT with PORT 0-65535"},
      {"host:-1", "expected HOST:PORT with PORT 0-65535"},
      {"host:80x", "expected HOST:PORT with PORT 0-65535"},
  };
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
    why = NULL;
    assert_int_equal(kx_net_split_host_port(bad[i].spec, KX_NET_PORT_NUMBER, host, sizeof host,
                                            port, sizeof port, &why),
                     -1);
    assert_string_equal(why, bad[i].why);
  }
  /* too long for the caller's buffers */
  assert_int_equal(kx_net_split_host_port("abcdefgh:1", 0, host, 8, port, sizeof port, &why), -1);
  assert_int_equal(kx_net_split_host_port("h:12345", 0, host, sizeof host, port, 5, &why), -1);
}

static void test_join(void **state) {
  (void)state;
  char out[64];
  kx_net_join_host_port("localhost", "7341", out, sizeof out);
  assert_string_equal(out, "localhost:7341");
  kx_net_join_host_port("::1", "7341", out, sizeof out);
  assert_string_equal(out, "[::1]:7341");
}

static struct sockaddr_in v4(const char *ip, int port) {
  struct sockaddr_in a = {.sin_family = AF_INET, .sin_port = htons((uint16_t)port)};
  inet_pton(AF_INET, ip, &a.sin_addr);
  return a;
}

static struct sockaddr_in6 v6(const char *ip, int port) {
  struct sockaddr_in6 a = {.sin6_family = AF_INET6, .sin6_port = htons((uint16_t)port)};
  inet_pton(AF_INET6, ip, &a.sin6_addr);
  return a;
}

static void test_loopback_rule(void **state) {
  (void)state;
  struct sockaddr_in lo = v4("127.1.2.3", 1), any = v4("0.0.0.0", 1);
  struct sockaddr_in6 lo6 = v6("::1", 1), mapped = v6("::ffff:127.0.0.1", 1), any6 = v6("::", 1);
  assert_true(kx_net_is_loopback((struct sockaddr *)&lo));
  assert_true(kx_net_is_loopback((struct sockaddr *)&lo6));
  assert_true(kx_net_is_loopback((struct sockaddr *)&mapped));
  assert_false(kx_net_is_loopback((struct sockaddr *)&any));
  assert_false(kx_net_is_loopback((struct sockaddr *)&any6));

  kx_error err;
  assert_int_equal(kx_net_check_tcp_auth((struct sockaddr *)&lo, 0, 0, "--tcp x", &err), 0);
  assert_int_equal(kx_net_check_tcp_auth((struct sockaddr *)&any, 1, 0, "--tcp x", &err), 0);
  assert_int_equal(kx_net_check_tcp_auth((struct sockaddr *)&any, 0, 1, "--tcp x", &err), 0);
  kx_error_clear(&err);
  assert_int_equal(kx_net_check_tcp_auth((struct sockaddr *)&any6, 0, 0, "--tcp [::]:1", &err), -1);
  assert_int_equal(err.code, KX_E_UNAUTHORIZED);
  assert_non_null(strstr(err.message, "--tcp [::]:1: :: is not a loopback address"));
  assert_non_null(strstr(err.message, "--token-file"));
  assert_non_null(strstr(err.message, "--insecure-tcp"));
}

static void test_addr_text(void **state) {
  (void)state;
  char out[KX_NET_ADDR_TEXT];
  struct sockaddr_in a = v4("10.0.0.7", 7341);
  struct sockaddr_in6 b = v6("fe80::1", 65535);
  struct sockaddr u = {.sa_family = AF_UNIX};
  assert_string_equal(kx_net_addr_text((struct sockaddr *)&a, out, sizeof out), "10.0.0.7:7341");
  assert_string_equal(kx_net_addr_text((struct sockaddr *)&b, out, sizeof out), "[fe80::1]:65535");
  assert_string_equal(kx_net_ip_text((struct sockaddr *)&b, out, sizeof out), "fe80::1");
  assert_string_equal(kx_net_addr_text(&u, out, sizeof out), "?");
  /* a socket that is not bound to an IP address */
  int fd = socket(AF_UNIX, SOCK_STREAM, 0);
  assert_string_equal(kx_net_socket_text(fd, 0, out, sizeof out), "?");
  assert_string_equal(kx_net_socket_text(fd, 1, out, sizeof out), "?");
  close(fd);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_split),
      cmocka_unit_test(test_join),
      cmocka_unit_test(test_loopback_rule),
      cmocka_unit_test(test_addr_text),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
