/* daemon/tls_ctx.c's rules: tls-cert and tls-key together, tls-client-ca needs them, and a
 * non-loopback TCP listener needs TLS and a token or client certificates unless
 * insecure-tcp; the client's address forms (kx_client_connect_addr) refused by name. */
#include <arpa/inet.h>
#include <netinet/in.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <sys/socket.h>

#include <cmocka.h>

#include "kxclient.h"
#include "settings_table.h"
#include "tls.h"

static struct sockaddr_in v4(const char *ip) {
  struct sockaddr_in a = {.sin_family = AF_INET, .sin_port = htons(7341)};
  inet_pton(AF_INET, ip, &a.sin_addr);
  return a;
}

static void test_settings_pair(void **state) {
  (void)state;
  kx_config cfg;
  kx_config_defaults(&cfg);
  kx_error err;
  assert_int_equal(kx_tls_check_settings(&cfg, &err), 0); /* no TLS */
  cfg.tls_cert = "c.pem";
  assert_int_equal(kx_tls_check_settings(&cfg, &err), -1);
  assert_non_null(strstr(err.message, "--tls-cert without --tls-key"));
  cfg.tls_cert = NULL;
  cfg.tls_key = "k.pem";
  assert_int_equal(kx_tls_check_settings(&cfg, &err), -1);
  assert_non_null(strstr(err.message, "--tls-key without --tls-cert"));
  cfg.tls_key = NULL;
  cfg.tls_client_ca = "ca.pem";
  assert_int_equal(kx_tls_check_settings(&cfg, &err), -1);
  assert_non_null(strstr(err.message, "--tls-client-ca"));
  cfg.tls_cert = "c.pem";
  cfg.tls_key = "k.pem";
  assert_int_equal(kx_tls_check_settings(&cfg, &err), 0);
  /* no TLS asked: no context, no error */
  kx_config_defaults(&cfg);
  void *ctx = (void *)&cfg;
  assert_int_equal(kx_tls_ctx_new(&cfg, &ctx, &err), 0);
  assert_null(ctx);
  cfg.tls_cert = "/nonexistent/c.pem";
  cfg.tls_key = "/nonexistent/k.pem";
  assert_int_equal(kx_tls_ctx_new(&cfg, &ctx, &err), -1);
  assert_non_null(strstr(err.message, "--tls-cert /nonexistent/c.pem"));
}

static void test_listen_rule(void **state) {
  (void)state;
  struct sockaddr_in lo = v4("127.0.0.1"), any = v4("0.0.0.0");
  const struct sockaddr *L = (const struct sockaddr *)&lo, *A = (const struct sockaddr *)&any;
  kx_config cfg;
  kx_config_defaults(&cfg);
  kx_error err;
  assert_int_equal(kx_tls_check_listen(&cfg, L, "--tcp x", &err), 0); /* loopback: anything */
  assert_int_equal(kx_tls_check_listen(&cfg, A, "--tcp 0.0.0.0:7341", &err), -1);
  assert_int_equal(err.code, KX_E_UNAUTHORIZED);
  assert_non_null(strstr(err.message, "--tcp 0.0.0.0:7341: 0.0.0.0 is not a loopback address"));
  assert_non_null(strstr(err.message, "plaintext"));
  assert_non_null(strstr(err.message, "--insecure-tcp"));
  cfg.has_token = 1; /* a token alone is not enough: it would travel in the clear */
  assert_int_equal(kx_tls_check_listen(&cfg, A, "--tcp x", &err), -1);
  assert_non_null(strstr(err.message, "--tls-cert"));
  cfg.tls_cert = "c.pem";
  cfg.tls_key = "k.pem";
  assert_int_equal(kx_tls_check_listen(&cfg, A, "--tcp x", &err), 0);
  cfg.has_token = 0; /* TLS without any authentication */
  assert_int_equal(kx_tls_check_listen(&cfg, A, "--tcp x", &err), -1);
  assert_non_null(strstr(err.message, "--token-file"));
  assert_non_null(strstr(err.message, "--tls-client-ca"));
  cfg.tls_client_ca = "ca.pem";
  assert_int_equal(kx_tls_check_listen(&cfg, A, "--tcp x", &err), 0);
  kx_config_defaults(&cfg);
  cfg.insecure_tcp = 1;
  assert_int_equal(kx_tls_check_listen(&cfg, A, "--tcp x", &err), 0);
}

static void test_client_addresses(void **state) {
  (void)state;
  kx_client *c = (kx_client *)1;
  kx_error err;
  assert_int_equal(kx_client_connect_addr("host:1", NULL, 1000, &c, &err), -1);
  assert_null(c);
  assert_int_equal(err.code, KX_E_BAD_REQUEST);
  assert_non_null(strstr(err.message, "tls:HOST:PORT"));
  assert_int_equal(kx_client_connect_addr("tls:no-port", NULL, 1000, &c, &err), -1);
  assert_non_null(strstr(err.message, "tls: expected HOST:PORT"));
  assert_int_equal(kx_client_connect_addr("unix:", NULL, 1000, &c, &err), -1);
  assert_non_null(strstr(err.message, "empty"));
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test(test_settings_pair),
      cmocka_unit_test(test_listen_rule),
      cmocka_unit_test(test_client_addresses),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
