/* The server's TLS context from tls-cert, tls-key and tls-client-ca, and the rule for
 * public TCP listeners; see tls.h. */
#include "tls.h"

#include <errno.h>
#include <openssl/err.h>
#include <openssl/ssl.h>
#include <openssl/x509.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>

#include "log.h"
#include "net.h"

/* OpenSSL's first error for a message ("no such file", "PEM routines::no start line"). */
static const char *ssl_reason(char *buf, size_t cap) {
  unsigned long e = ERR_peek_error();
  if (e == 0)
    snprintf(buf, cap, "not loaded");
  else
    ERR_error_string_n(e, buf, cap);
  ERR_clear_error();
  return buf;
}

/* A regular file (a FIFO would block the loop thread at SIGHUP). A key others can read is
 * logged: it belongs to the daemon's user (mode 0600 or 0640). */
static int check_file(const char *flag, const char *path, int secret, kx_error *err) {
  struct stat st;
  if (stat(path, &st) < 0)
    return kx_fail(err, KX_E_IO_ERROR, "%s %s: %s", flag, path, strerror(errno));
  if (!S_ISREG(st.st_mode))
    return kx_fail(err, KX_E_IO_ERROR, "%s %s: not a regular file", flag, path);
  if (secret && (st.st_mode & 0007) != 0)
    kx_log_warn("%s %s: the private key is readable by every user (mode %04o); make it 0600 "
                "or 0640, owned by the daemon's user",
                flag, path, (unsigned)(st.st_mode & 07777));
  return 0;
}

static int fail_ssl(kx_error *err, SSL_CTX *ctx, const char *flag, const char *path,
                    const char *what) {
  char why[256];
  ssl_reason(why, sizeof why);
  SSL_CTX_free(ctx);
  return kx_fail(err, KX_E_BAD_REQUEST, "%s %s: %s%s", flag, path, what, why);
}

/* Client certificates: required, and verified against the CA file's certificates. */
static int load_client_ca(SSL_CTX *ctx, const char *ca, kx_error *err) {
  if (SSL_CTX_load_verify_locations(ctx, ca, NULL) != 1)
    return fail_ssl(err, ctx, "--tls-client-ca", ca, "");
  STACK_OF(X509_NAME) *names = SSL_load_client_CA_file(ca);
  if (names == NULL)
    return fail_ssl(err, ctx, "--tls-client-ca", ca, "no CA certificate: ");
  SSL_CTX_set_client_CA_list(ctx, names); /* the CAs the server names to the client */
  SSL_CTX_set_verify(ctx, SSL_VERIFY_PEER | SSL_VERIFY_FAIL_IF_NO_PEER_CERT, NULL);
  return 0;
}

int kx_tls_ctx_new(const kx_config *cfg, void **out, kx_error *err) {
  *out = NULL;
  if (kx_tls_check_settings(cfg, err) < 0)
    return -1;
  if (cfg->tls_cert == NULL)
    return 0; /* no TLS */
  if (check_file("--tls-cert", cfg->tls_cert, 0, err) < 0 ||
      check_file("--tls-key", cfg->tls_key, 1, err) < 0 ||
      (cfg->tls_client_ca != NULL && check_file("--tls-client-ca", cfg->tls_client_ca, 0, err) < 0))
    return -1;
  SSL_CTX *ctx = SSL_CTX_new(TLS_server_method());
  if (ctx == NULL)
    return kx_fail(err, KX_E_INTERNAL, "TLS: out of memory");
  SSL_CTX_set_min_proto_version(ctx, TLS1_2_VERSION);
  SSL_CTX_set_mode(ctx, SSL_MODE_RELEASE_BUFFERS); /* idle connections hold no record buffers */
  /* no resumption: every connection shows the certificate loaded now (a reload takes at once)
   * and the daemon keeps no session state */
  SSL_CTX_set_session_cache_mode(ctx, SSL_SESS_CACHE_OFF);
  SSL_CTX_set_options(ctx, SSL_OP_NO_TICKET | SSL_OP_NO_RENEGOTIATION);
  SSL_CTX_set_num_tickets(ctx, 0);
  if (SSL_CTX_use_certificate_chain_file(ctx, cfg->tls_cert) != 1)
    return fail_ssl(err, ctx, "--tls-cert", cfg->tls_cert, "");
  if (SSL_CTX_use_PrivateKey_file(ctx, cfg->tls_key, SSL_FILETYPE_PEM) != 1)
    return fail_ssl(err, ctx, "--tls-key", cfg->tls_key,
                    ERR_GET_REASON(ERR_peek_last_error()) == X509_R_KEY_VALUES_MISMATCH
                        ? "does not match --tls-cert: "
                        : "");
  if (SSL_CTX_check_private_key(ctx) != 1)
    return fail_ssl(err, ctx, "--tls-key", cfg->tls_key, "does not match --tls-cert: ");
  if (cfg->tls_client_ca != NULL && load_client_ca(ctx, cfg->tls_client_ca, err) < 0)
    return -1;
  *out = ctx;
  return 0;
}

void kx_tls_ctx_free(void *ctx) { SSL_CTX_free(ctx); }

void kx_tls_ctx_describe(void *ctx, char *out, size_t cap) {
  X509 *x = SSL_CTX_get0_certificate(ctx);
  BIO *b = BIO_new(BIO_s_mem());
  snprintf(out, cap, "?");
  if (x == NULL || b == NULL) {
    BIO_free(b);
    return;
  }
  BIO_puts(b, "subject ");
  X509_NAME_print_ex(b, X509_get_subject_name(x), 0, XN_FLAG_RFC2253);
  BIO_puts(b, ", expires ");
  ASN1_TIME_print(b, X509_get0_notAfter(x));
  int n = BIO_read(b, out, (int)cap - 1);
  out[n > 0 ? n : 0] = '\0';
  BIO_free(b);
}

int kx_tls_check_settings(const kx_config *cfg, kx_error *err) {
  if ((cfg->tls_cert == NULL) != (cfg->tls_key == NULL))
    return kx_fail(err, KX_E_BAD_REQUEST, "%s: give both --tls-cert FILE and --tls-key FILE",
                   cfg->tls_cert != NULL ? "--tls-cert without --tls-key"
                                         : "--tls-key without --tls-cert");
  if (cfg->tls_client_ca != NULL && cfg->tls_cert == NULL)
    return kx_fail(err, KX_E_BAD_REQUEST,
                   "--tls-client-ca: client certificates need TLS: give --tls-cert FILE and "
                   "--tls-key FILE too");
  return 0;
}

int kx_tls_check_listen(const kx_config *cfg, const struct sockaddr *sa, const char *what,
                        kx_error *err) {
  if (cfg->insecure_tcp || kx_net_is_loopback(sa))
    return 0;
  char addr[KX_NET_ADDR_TEXT];
  kx_net_ip_text(sa, addr, sizeof addr);
  if (cfg->tls_cert == NULL)
    return kx_fail(err, KX_E_UNAUTHORIZED,
                   "%s: %s is not a loopback address and TCP there would be plaintext, so "
                   "anyone on the path could read the motions and the token; give --tls-cert "
                   "FILE and --tls-key FILE (with --token-file FILE or --tls-client-ca FILE), "
                   "or --insecure-tcp to listen in plaintext",
                   what, addr);
  if (!cfg->has_token && cfg->tls_client_ca == NULL)
    return kx_fail(err, KX_E_UNAUTHORIZED,
                   "%s: %s is not a loopback address and the daemon has no token, so anyone "
                   "who can reach it could write files; give --token-file FILE (clients then "
                   "send that token) or --tls-client-ca FILE (clients then show a certificate), "
                   "or --insecure-tcp to listen without one",
                   what, addr);
  return 0;
}
