/* The S3 root lease; see s3_lock.h. */
#include "store/s3_lock.h"

#include <libxml/parser.h>
#include <libxml/tree.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "store/s3_http.h"
#include "store/s3_sign.h"

#define SUFFIX ".lock"
#define BODY_MAX 768

struct kx_s3_lock {
  pthread_mutex_t mu; /* cfg.cred, etag, lost, stop */
  pthread_cond_t wake;
  pthread_t renewer;
  int started, stop, lost;
  unsigned long renewals;
  kx_s3_config cfg;
  CURL *h;
  char key[KX_S3_KEY_MAX];
  char etag[KX_S3_ETAG_MAX];
  char owner[33]; /* random, this holder's */
  char host[128], boot[96];
  long pid;
  unsigned long long start; /* the process's start time, clock ticks after boot */
};

/* What a lease object says about its holder. */
typedef struct holder {
  char owner[33], host[128], boot[96];
  long pid;
  unsigned long long start;
} holder;

static unsigned long long proc_start(long pid) { /* 0: no such process */
  char path[64], buf[1024];
  snprintf(path, sizeof path, "/proc/%ld/stat", pid);
  FILE *f = fopen(path, "r");
  if (f == NULL)
    return 0;
  size_t n = fread(buf, 1, sizeof buf - 1, f);
  fclose(f);
  buf[n] = 0;
  char *p = strrchr(buf, ')'); /* the name may hold spaces and parentheses */
  if (p == NULL)
    return 0;
  char *save = NULL, *tok = strtok_r(p + 1, " ", &save);
  for (int field = 3; tok != NULL && field < 22; field++) tok = strtok_r(NULL, " ", &save);
  return tok != NULL ? strtoull(tok, NULL, 10) : 0; /* field 22, starttime (proc(5)) */
}

static void read_line(const char *path, char *out, size_t cap) {
  out[0] = 0;
  FILE *f = fopen(path, "r");
  if (f == NULL)
    return;
  if (fgets(out, (int)cap, f) == NULL)
    out[0] = 0;
  out[strcspn(out, "\n")] = 0;
  fclose(f);
}

static void identify(kx_s3_lock *l) {
  if (gethostname(l->host, sizeof l->host) != 0)
    l->host[0] = 0;
  l->host[sizeof l->host - 1] = 0;
  l->host[strcspn(l->host, "\n= ")] = 0;
  /* where a pid names one process: this boot of the host, in this pid namespace (two
   * containers may share a host name and a boot) */
  char id[40], ns[48];
  read_line("/proc/sys/kernel/random/boot_id", id, sizeof id);
  ssize_t n = readlink("/proc/self/ns/pid", ns, sizeof ns - 1);
  ns[n > 0 ? n : 0] = 0;
  snprintf(l->boot, sizeof l->boot, "%s %s", id, ns);
  l->pid = (long)getpid();
  l->start = proc_start(l->pid);
  unsigned char r[16] = {0};
  FILE *f = fopen("/dev/urandom", "rb");
  if (f == NULL || fread(r, 1, sizeof r, f) != sizeof r) {
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    memcpy(r, &ts, sizeof ts < sizeof r ? sizeof ts : sizeof r);
    r[15] ^= (unsigned char)l->pid;
  }
  if (f != NULL)
    fclose(f);
  for (int i = 0; i < 16; i++) snprintf(l->owner + 2 * i, 3, "%02x", r[i]);
}

static int body_of(const kx_s3_lock *l, char *out, size_t cap) {
  return snprintf(out, cap,
                  "kimodo-exportd root lease\nroot=s3://%s/%s\nowner=%s\nhost=%s\nboot=%s\n"
                  "pid=%ld\nstart=%llu\nrenewal=%lu\n",
                  l->cfg.bucket, l->cfg.prefix, l->owner, l->host, l->boot, l->pid, l->start,
                  l->renewals);
}

static void field(const char *body, const char *name, char *out, size_t cap) {
  out[0] = 0;
  size_t n = strlen(name);
  for (const char *p = body; p && *p; p = strchr(p, '\n'), p = p ? p + 1 : NULL)
    if (strncmp(p, name, n) == 0 && p[n] == '=') {
      size_t len = strcspn(p + n + 1, "\n");
      if (len >= cap)
        len = cap - 1;
      memcpy(out, p + n + 1, len);
      out[len] = 0;
      return;
    }
}

static void parse_holder(const char *body, holder *h) {
  char num[32];
  field(body, "owner", h->owner, sizeof h->owner);
  field(body, "host", h->host, sizeof h->host);
  field(body, "boot", h->boot, sizeof h->boot);
  field(body, "pid", num, sizeof num);
  h->pid = strtol(num, NULL, 10);
  field(body, "start", num, sizeof num);
  h->start = strtoull(num, NULL, 10);
}

/* A request of the lock's with a deadline of the S3 timeout from now. */
static int request(kx_s3_lock *l, kx_s3_request *r, kx_s3_response *resp, kx_error *err) {
  kx_s3_credentials cred;
  pthread_mutex_lock(&l->mu);
  cred = l->cfg.cred;
  pthread_mutex_unlock(&l->mu);
  r->deadline_ms = l->cfg.timeout_ms > 0 ? kx_s3_now_ms() + l->cfg.timeout_ms : 0;
  int rc = kx_s3_http(l->h, &l->cfg, &cred, r, resp, err);
  memset(&cred, 0, sizeof cred);
  return rc;
}

/* The keys of one ListObjectsV2 page: appended to *keys; *token the next page's, "" none. */
static int list_page(const char *body, size_t len, char ***keys, int *n, char *token, size_t cap) {
  xmlDocPtr doc = body && len
                      ? xmlReadMemory(body, (int)len, "list.xml", NULL,
                                      XML_PARSE_NONET | XML_PARSE_NOERROR | XML_PARSE_NOWARNING)
                      : NULL;
  xmlNodePtr root = doc ? xmlDocGetRootElement(doc) : NULL;
  if (root == NULL || strcmp((const char *)root->name, "ListBucketResult") != 0) {
    xmlFreeDoc(doc);
    return -1;
  }
  int rc = 0, truncated = 0;
  token[0] = 0;
  for (xmlNodePtr c = root->children; c != NULL && rc == 0; c = c->next) {
    if (c->type != XML_ELEMENT_NODE)
      continue;
    xmlChar *t = xmlNodeGetContent(c);
    const char *text = t ? (const char *)t : "";
    if (strcmp((const char *)c->name, "IsTruncated") == 0)
      truncated = strcmp(text, "true") == 0;
    else if (strcmp((const char *)c->name, "NextContinuationToken") == 0)
      snprintf(token, cap, "%s", text);
    else if (strcmp((const char *)c->name, "Contents") == 0) {
      for (xmlNodePtr k = c->children; k != NULL; k = k->next)
        if (k->type == XML_ELEMENT_NODE && strcmp((const char *)k->name, "Key") == 0) {
          xmlChar *kt = xmlNodeGetContent(k);
          char **p = realloc(*keys, (size_t)(*n + 1) * sizeof **keys);
          char *dup = p ? strdup(kt ? (const char *)kt : "") : NULL;
          xmlFree(kt);
          if (p != NULL)
            *keys = p;
          if (dup == NULL) {
            rc = -1;
            break;
          }
          (*keys)[(*n)++] = dup;
        }
    }
    xmlFree(t);
  }
  if (!truncated)
    token[0] = 0;
  xmlFreeDoc(doc);
  return rc;
}

static void free_keys(char **keys, int n) {
  for (int i = 0; i < n; i++) free(keys[i]);
  free(keys);
}

/* Every lease key in the bucket. */
static int list_leases(kx_s3_lock *l, char ***keys, int *n, kx_error *err) {
  char token[1024] = "", q[4096];
  *keys = NULL;
  *n = 0;
  do {
    kx_s3_param p[3] = {{"list-type", "2"}, {"prefix", KX_S3_LOCK_AREA}};
    int np = 2;
    if (token[0])
      p[np++] = (kx_s3_param){"continuation-token", token};
    if (kx_s3_query(p, np, q, sizeof q) < 0)
      return kx_fail(err, KX_E_IO_ERROR, "S3: listing root leases: a token is too long");
    kx_s3_request r = {.method = "GET", .query = q};
    kx_s3_response resp;
    int rc = request(l, &r, &resp, err);
    if (rc == 0)
      rc = kx_s3_status(&l->cfg, &r, &resp, err);
    if (rc == 0 && list_page(resp.body, resp.len, keys, n, token, sizeof token) < 0)
      rc = kx_fail(err, KX_E_IO_ERROR, "S3: GET s3://%s/?list-type=2: not a ListBucketResult",
                   l->cfg.bucket);
    kx_s3_response_free(&resp);
    if (rc < 0) {
      free_keys(*keys, *n);
      *keys = NULL;
      *n = 0;
      return -1;
    }
  } while (token[0]);
  return 0;
}

/* Whether a lease is held by a live process other than l. */
static int live_other(const kx_s3_lock *l, const holder *h, const kx_s3_response *resp) {
  if (strcmp(h->owner, l->owner) == 0)
    return 0;
  if (h->host[0] && strcmp(h->host, l->host) == 0 && h->boot[0] && strcmp(h->boot, l->boot) == 0)
    return h->pid > 0 && proc_start(h->pid) == h->start; /* this host: is it running? */
  if (resp->date < 0 || resp->last_modified < 0)
    return 1; /* no clock to judge by: as if live */
  return resp->date - resp->last_modified <= KX_S3_LEASE_S;
}

/* The prefix a lease key stands for, or NULL when key is not a lease's. */
static const char *lease_prefix(const char *key, char *out, size_t cap) {
  size_t a = strlen(KX_S3_LOCK_AREA), n = strlen(key), s = strlen(SUFFIX);
  if (n < a + s || strncmp(key, KX_S3_LOCK_AREA, a) != 0 || strcmp(key + n - s, SUFFIX) != 0 ||
      n - a - s >= cap)
    return NULL;
  memcpy(out, key + a, n - a - s);
  out[n - a - s] = 0;
  return out;
}

/* Looks at every lease on a prefix equal to, inside or around l's. 1 with *err naming the
 * first live other holder; -1 with the server's error. *mine_etag: the ETag of a stale lease on
 * l's own key ("" none; `found` 1 when the key is there at all). */
static int scan(kx_s3_lock *l, char *mine_etag, int *found, kx_error *err) {
  char **keys;
  int n, rc = 0;
  if (list_leases(l, &keys, &n, err) < 0)
    return -1;
  mine_etag[0] = 0;
  *found = 0;
  const size_t plen = strlen(l->cfg.prefix);
  for (int i = 0; i < n && rc == 0; i++) {
    char other[KX_S3_KEY_MAX];
    if (lease_prefix(keys[i], other, sizeof other) == NULL)
      continue;
    size_t olen = strlen(other);
    int inside = olen < plen && strncmp(l->cfg.prefix, other, olen) == 0;
    int around = olen > plen && strncmp(other, l->cfg.prefix, plen) == 0;
    int same = olen == plen && strcmp(other, l->cfg.prefix) == 0;
    if (!inside && !around && !same)
      continue;
    kx_s3_request r = {.method = "GET", .key = keys[i]};
    kx_s3_response resp;
    if ((rc = request(l, &r, &resp, err)) == 0 && resp.status == 404) {
      kx_s3_response_free(&resp); /* released meanwhile */
      continue;
    }
    if (rc == 0)
      rc = kx_s3_status(&l->cfg, &r, &resp, err);
    holder h;
    memset(&h, 0, sizeof h);
    if (rc == 0)
      parse_holder(resp.body ? resp.body : "", &h);
    int conflict = rc == 0 && live_other(l, &h, &resp);
    if (conflict && same)
      rc = kx_fail(err, KX_E_IO_ERROR,
                   "another kimodo-exportd (host %s, pid %ld) is already using output root "
                   "'s3://%s/%s' (it holds its lease '%s'); refusing to start",
                   kx_quote(h.host).s, h.pid, l->cfg.bucket, kx_quote(l->cfg.prefix).s,
                   kx_quote(keys[i]).s);
    else if (conflict)
      rc = kx_fail(err, KX_E_IO_ERROR,
                   "output root 's3://%s/%s' lies %s 's3://%s/%s', the output root of another "
                   "kimodo-exportd (host %s, pid %ld; lease '%s'); refusing to start",
                   l->cfg.bucket, kx_quote(l->cfg.prefix).s, inside ? "inside" : "around",
                   l->cfg.bucket, kx_quote(other).s, kx_quote(h.host).s, h.pid,
                   kx_quote(keys[i]).s);
    else if (rc == 0 && same) {
      *found = 1;
      snprintf(mine_etag, KX_S3_ETAG_MAX, "%s", strcmp(h.owner, l->owner) ? resp.etag : "");
    }
    kx_s3_response_free(&resp);
    if (conflict)
      rc = 1;
  }
  free_keys(keys, n);
  return rc;
}

/* Writes the lease: If-None-Match: * when etag is NULL, else If-Match etag. On success
 * l->etag is the new ETag; a 412 is io_error with *taken = 1 (another holder won). */
static int put_lease(kx_s3_lock *l, const char *etag, int *taken, kx_error *err) {
  char body[BODY_MAX], cond[KX_S3_ETAG_MAX + 16];
  int len = body_of(l, body, sizeof body);
  kx_s3_request r = {.method = "PUT",
                     .key = l->key,
                     .body = body,
                     .body_len = len > 0 && len < BODY_MAX ? (size_t)len : 0,
                     .header = cond};
  kx_s3_response resp;
  int rc = 0;
  /* If-Match with the ETag as sent (quoted), then without its quotes: Ceph RGW 16 compares
   * the bare value and answers 412 to the quoted one */
  for (int bare = 0; bare < 2; bare++) {
    size_t n = etag ? strlen(etag) : 0;
    if (etag == NULL)
      snprintf(cond, sizeof cond, "If-None-Match: *");
    else if (bare && n >= 2 && etag[0] == '"' && etag[n - 1] == '"')
      snprintf(cond, sizeof cond, "If-Match: %.*s", (int)n - 2, etag + 1);
    else if (bare)
      break;
    else
      snprintf(cond, sizeof cond, "If-Match: %s", etag);
    if (bare)
      kx_s3_response_free(&resp);
    rc = request(l, &r, &resp, err);
    if (rc < 0 || resp.status != 412 || etag == NULL)
      break;
  }
  *taken = rc == 0 && resp.status == 412;
  if (*taken)
    rc = kx_fail(err, KX_E_IO_ERROR,
                 "output root 's3://%s/%s': another kimodo-exportd took its lease 's3://%s/%s' "
                 "meanwhile; refusing to go on",
                 l->cfg.bucket, kx_quote(l->cfg.prefix).s, l->cfg.bucket, kx_quote(l->key).s);
  else if (rc == 0)
    rc = kx_s3_status(&l->cfg, &r, &resp, err);
  if (rc == 0) {
    pthread_mutex_lock(&l->mu);
    snprintf(l->etag, sizeof l->etag, "%s", resp.etag);
    pthread_mutex_unlock(&l->mu);
  }
  kx_s3_response_free(&resp);
  return rc;
}

static void delete_lease(kx_s3_lock *l) {
  kx_s3_request r = {.method = "DELETE", .key = l->key};
  kx_s3_response resp;
  kx_error ignored;
  request(l, &r, &resp, &ignored);
  kx_s3_response_free(&resp);
}

static void *renew(void *arg) {
  kx_s3_lock *l = arg;
  pthread_mutex_lock(&l->mu);
  while (!l->stop && !l->lost) {
    struct timespec until;
    clock_gettime(CLOCK_REALTIME, &until);
    until.tv_sec += KX_S3_LEASE_S / 4;
    while (!l->stop && pthread_cond_timedwait(&l->wake, &l->mu, &until) == 0) {
    }
    if (l->stop)
      break;
    char etag[KX_S3_ETAG_MAX];
    snprintf(etag, sizeof etag, "%s", l->etag);
    l->renewals++;
    pthread_mutex_unlock(&l->mu);
    kx_error err;
    int taken = 0;
    put_lease(l, etag, &taken, &err);
    pthread_mutex_lock(&l->mu);
    if (taken) /* else a server error or a timeout: try again at the next round */
      l->lost = 1;
  }
  pthread_mutex_unlock(&l->mu);
  return NULL;
}

static void lock_free(kx_s3_lock *l) {
  if (l->h != NULL)
    curl_easy_cleanup(l->h);
  pthread_cond_destroy(&l->wake);
  pthread_mutex_destroy(&l->mu);
  memset(&l->cfg.cred, 0, sizeof l->cfg.cred);
  free(l);
}

int kx_s3_lock_take(const kx_s3_config *cfg, kx_s3_lock **out, kx_error *err) {
  *out = NULL;
  kx_s3_lock *l = calloc(1, sizeof *l);
  if (l == NULL)
    return kx_fail(err, KX_E_INTERNAL, "out of memory");
  pthread_mutex_init(&l->mu, NULL);
  pthread_cond_init(&l->wake, NULL);
  l->cfg = *cfg;
  identify(l);
  int n = snprintf(l->key, sizeof l->key, "%s%s%s", KX_S3_LOCK_AREA, cfg->prefix, SUFFIX);
  if (n < 0 || (size_t)n >= sizeof l->key) {
    lock_free(l);
    return kx_fail(err, KX_E_BAD_PATH,
                   "output root: the prefix of 's3://%s/%s' is too long for "
                   "its lease key (at most %d bytes)",
                   cfg->bucket, kx_quote(cfg->prefix).s,
                   (int)(KX_S3_KEY_MAX - 1 - strlen(KX_S3_LOCK_AREA SUFFIX)));
  }
  if ((l->h = kx_s3_handle_new()) == NULL) {
    lock_free(l);
    return kx_fail(err, KX_E_INTERNAL, "S3: curl_easy_init failed");
  }
  char stale[KX_S3_ETAG_MAX], again[KX_S3_ETAG_MAX];
  int found = 0, taken = 0, rc = scan(l, stale, &found, err);
  if (rc == 0 && put_lease(l, found ? stale : NULL, &taken, err) < 0)
    rc = taken ? 1 : -1;
  if (rc != 0) {
    lock_free(l);
    return rc > 0 ? -1 : -2;
  }
  /* another daemon may have written its lease on a nested prefix since the first look */
  if ((rc = scan(l, again, &found, err)) != 0) {
    delete_lease(l);
    lock_free(l);
    return rc > 0 ? -1 : -2;
  }
  /* renewals and the release are short: a hung server must not hold a shutdown long */
  if (l->cfg.timeout_ms <= 0 || l->cfg.timeout_ms > 10000)
    l->cfg.timeout_ms = 10000;
  if (pthread_create(&l->renewer, NULL, renew, l) != 0) {
    delete_lease(l);
    lock_free(l);
    return kx_fail(err, KX_E_INTERNAL, "S3: cannot start the lease's renewal thread");
  }
  l->started = 1;
  *out = l;
  return 0;
}

int kx_s3_lock_lost(kx_s3_lock *l) {
  pthread_mutex_lock(&l->mu);
  int lost = l->lost;
  pthread_mutex_unlock(&l->mu);
  return lost;
}

void kx_s3_lock_set_credentials(kx_s3_lock *l, const kx_s3_credentials *cred) {
  pthread_mutex_lock(&l->mu);
  l->cfg.cred = *cred;
  pthread_mutex_unlock(&l->mu);
}

void kx_s3_lock_release(kx_s3_lock *l) {
  if (l == NULL)
    return;
  pthread_mutex_lock(&l->mu);
  l->stop = 1;
  pthread_cond_broadcast(&l->wake);
  pthread_mutex_unlock(&l->mu);
  if (l->started)
    pthread_join(l->renewer, NULL);
  if (!l->lost)
    delete_lease(l);
  lock_free(l);
}
