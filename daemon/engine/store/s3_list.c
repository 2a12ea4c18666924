/* ListObjectsV2: a page's XML through libxml2, and the pages one after another by their
 * continuation tokens; see s3_read.h. */
#include "store/s3_read.h"

#include <errno.h>
#include <libxml/parser.h>
#include <libxml/tree.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "store/s3_sign.h"

static xmlNodePtr child(xmlNodePtr n, const char *name) {
  for (xmlNodePtr c = n ? n->children : NULL; c != NULL; c = c->next)
    if (c->type == XML_ELEMENT_NODE && strcmp((const char *)c->name, name) == 0)
      return c;
  return NULL;
}

static char *text_of(xmlNodePtr n) { /* malloc'd; "" for a missing node, NULL out of memory */
  xmlChar *t = n ? xmlNodeGetContent(n) : NULL;
  char *s = strdup(t ? (const char *)t : "");
  xmlFree(t);
  return s;
}

void kx_s3_list_page_free(kx_s3_list_page *p) {
  for (int i = 0; i < p->n; i++) free(p->objects[i].key);
  free(p->objects);
  free(p->next_token);
  memset(p, 0, sizeof *p);
}

/* One <Contents>: its Key (not empty) and Size (digits); -1 when either is not so. */
static int one_object(xmlNodePtr c, kx_s3_object *o) {
  xmlNodePtr k = child(c, "Key");
  o->key = k ? text_of(k) : NULL;
  char *size = text_of(child(c, "Size"));
  int rc =
      o->key && o->key[0] && size && size[0] && strspn(size, "0123456789") == strlen(size) ? 0 : -1;
  if (rc == 0) {
    errno = 0;
    o->size = strtoull(size, NULL, 10);
    rc = errno == 0 ? 0 : -1;
  }
  free(size);
  return rc;
}

int kx_s3_xml_list_page(const char *body, size_t len, kx_s3_list_page *out) {
  memset(out, 0, sizeof *out);
  if (body == NULL || len == 0 || len > 64u << 20)
    return -1;
  xmlDocPtr doc = xmlReadMemory(body, (int)len, "s3.xml", NULL,
                                XML_PARSE_NONET | XML_PARSE_NOERROR | XML_PARSE_NOWARNING);
  xmlNodePtr root = doc ? xmlDocGetRootElement(doc) : NULL;
  if (root == NULL || strcmp((const char *)root->name, "ListBucketResult") != 0) {
    xmlFreeDoc(doc);
    return -1;
  }
  int cap = 0, rc = 0;
  for (xmlNodePtr c = root->children; c != NULL && rc == 0; c = c->next) {
    if (c->type != XML_ELEMENT_NODE || strcmp((const char *)c->name, "Contents") != 0)
      continue;
    if (out->n == cap) {
      cap = cap ? cap * 2 : 64;
      void *p = realloc(out->objects, (size_t)cap * sizeof *out->objects);
      if (p == NULL) {
        rc = -1;
        break;
      }
      out->objects = p;
    }
    rc = one_object(c, &out->objects[out->n++]);
  }
  char *trunc = text_of(child(root, "IsTruncated"));
  out->truncated = trunc != NULL && strcmp(trunc, "true") == 0;
  free(trunc);
  out->next_token = text_of(child(root, "NextContinuationToken"));
  if (out->next_token == NULL)
    rc = -1;
  xmlFreeDoc(doc);
  if (rc < 0)
    kx_s3_list_page_free(out);
  return rc;
}

/* One page's request: list-type=2, the prefix, max-keys, the token from the page before. */
static int list_query(const char *prefix, int page_keys, const char *token, char *q, size_t cap) {
  char keys[16];
  kx_s3_param p[4] = {{"list-type", "2"}, {"prefix", prefix}};
  int n = 2;
  if (page_keys > 0) {
    snprintf(keys, sizeof keys, "%d", page_keys);
    p[n++] = (kx_s3_param){"max-keys", keys};
  }
  if (token && *token)
    p[n++] = (kx_s3_param){"continuation-token", token};
  return kx_s3_query(p, n, q, cap);
}

int kx_s3_list(kx_s3_reader *r, const char *prefix, int page_keys, kx_s3_list_fn fn, void *ctx,
               kx_error *err) {
  const kx_s3_config *cfg = kx_s3_reader_config(r);
  char *token = NULL;
  int rc = 0, pages = 0;
  for (;;) {
    char q[4 * KX_S3_KEY_MAX + 4096];
    if (list_query(prefix, page_keys, token, q, sizeof q) < 0) {
      rc = kx_fail(err, KX_E_IO_ERROR,
                   "S3: listing s3://%s/%s: the continuation token is too "
                   "long",
                   cfg->bucket, prefix);
      break;
    }
    kx_s3_request req = {.method = "GET", .query = q};
    kx_s3_response resp;
    kx_s3_list_page page;
    if ((rc = kx_s3_reader_call(r, &req, &resp, err)) == 0 &&
        kx_s3_xml_list_page(resp.body, resp.len, &page) < 0)
      rc = kx_fail(err, KX_E_IO_ERROR,
                   "S3: listing s3://%s/%s: page %d is not a "
                   "ListBucketResult",
                   cfg->bucket, prefix, pages + 1);
    kx_s3_response_free(&resp);
    if (rc < 0)
      break;
    pages++;
    for (int i = 0; i < page.n && rc == 0; i++)
      if (strncmp(page.objects[i].key, prefix, strlen(prefix)) == 0)
        rc = fn(ctx, page.objects[i].key, page.objects[i].size, err);
    /* a truncated page without a token (or the same one again) would list forever */
    int more = page.truncated && page.next_token[0] && !(token && !strcmp(token, page.next_token));
    if (rc == 0 && page.truncated && !more)
      rc = kx_fail(err, KX_E_IO_ERROR,
                   "S3: listing s3://%s/%s: page %d is truncated but gives "
                   "no new continuation token",
                   cfg->bucket, prefix, pages);
    free(token);
    token = more ? page.next_token : NULL;
    if (more)
      page.next_token = NULL;
    kx_s3_list_page_free(&page);
    if (rc < 0 || !more)
      break;
  }
  free(token);
  return rc < 0 ? -1 : 0;
}
