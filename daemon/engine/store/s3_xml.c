/* S3's XML through libxml2; see s3_xml.h. */
#include "store/s3_xml.h"

#include <libxml/parser.h>
#include <libxml/tree.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static xmlDocPtr parse(const char *body, size_t len) {
  if (body == NULL || len == 0 || len > 64u << 20)
    return NULL;
  return xmlReadMemory(body, (int)len, "s3.xml", NULL,
                       XML_PARSE_NONET | XML_PARSE_NOERROR | XML_PARSE_NOWARNING);
}

static xmlNodePtr find(xmlNodePtr n, const char *name) {
  for (; n != NULL; n = n->next) {
    if (n->type != XML_ELEMENT_NODE)
      continue;
    if (strcmp((const char *)n->name, name) == 0)
      return n;
    xmlNodePtr in = find(n->children, name);
    if (in != NULL)
      return in;
  }
  return NULL;
}

static xmlNodePtr child(xmlNodePtr n, const char *name) {
  for (xmlNodePtr c = n ? n->children : NULL; c != NULL; c = c->next)
    if (c->type == XML_ELEMENT_NODE && strcmp((const char *)c->name, name) == 0)
      return c;
  return NULL;
}

static char *text_of(xmlNodePtr n) { /* malloc'd; "" for a missing node */
  xmlChar *t = n ? xmlNodeGetContent(n) : NULL;
  char *s = strdup(t ? (const char *)t : "");
  xmlFree(t);
  return s;
}

int kx_s3_xml_text(const char *body, size_t len, const char *name, char *out, size_t cap) {
  xmlDocPtr doc = parse(body, len);
  if (doc == NULL)
    return -1;
  xmlNodePtr n = find(xmlDocGetRootElement(doc), name);
  int found = 0;
  if (n != NULL) {
    char *t = text_of(n);
    if (t != NULL) {
      snprintf(out, cap, "%s", t);
      found = 1;
    }
    free(t);
  }
  xmlFreeDoc(doc);
  return found;
}

void kx_s3_upload_page_free(kx_s3_upload_page *p) {
  for (int i = 0; i < p->n; i++) {
    free(p->uploads[i].key);
    free(p->uploads[i].upload_id);
  }
  free(p->uploads);
  free(p->next_key);
  free(p->next_upload_id);
  memset(p, 0, sizeof *p);
}

int kx_s3_xml_upload_page(const char *body, size_t len, kx_s3_upload_page *out) {
  memset(out, 0, sizeof *out);
  xmlDocPtr doc = parse(body, len);
  xmlNodePtr root = doc ? xmlDocGetRootElement(doc) : NULL;
  if (root == NULL || strcmp((const char *)root->name, "ListMultipartUploadsResult") != 0) {
    xmlFreeDoc(doc);
    return -1;
  }
  int cap = 0, rc = 0;
  for (xmlNodePtr c = root->children; c != NULL && rc == 0; c = c->next) {
    if (c->type != XML_ELEMENT_NODE || strcmp((const char *)c->name, "Upload") != 0)
      continue;
    if (out->n == cap) {
      cap = cap ? cap * 2 : 16;
      void *p = realloc(out->uploads, (size_t)cap * sizeof *out->uploads);
      if (p == NULL) {
        rc = -1;
        break;
      }
      out->uploads = p;
    }
    kx_s3_upload *u = &out->uploads[out->n++];
    u->key = text_of(child(c, "Key"));
    u->upload_id = text_of(child(c, "UploadId"));
    if (u->key == NULL || u->upload_id == NULL)
      rc = -1;
  }
  char *trunc = text_of(child(root, "IsTruncated"));
  out->truncated = trunc != NULL && strcmp(trunc, "true") == 0;
  free(trunc);
  out->next_key = text_of(child(root, "NextKeyMarker"));
  out->next_upload_id = text_of(child(root, "NextUploadIdMarker"));
  if (out->next_key == NULL || out->next_upload_id == NULL)
    rc = -1;
  xmlFreeDoc(doc);
  if (rc < 0)
    kx_s3_upload_page_free(out);
  return rc;
}

char *kx_s3_xml_complete(const char (*etags)[KX_S3_ETAG_MAX], int n, size_t *len) {
  xmlDocPtr doc = xmlNewDoc(BAD_CAST "1.0");
  xmlNodePtr root = doc ? xmlNewNode(NULL, BAD_CAST "CompleteMultipartUpload") : NULL;
  if (root == NULL) {
    xmlFreeDoc(doc);
    return NULL;
  }
  xmlDocSetRootElement(doc, root);
  int ok = 1;
  for (int i = 0; i < n && ok; i++) {
    char num[16];
    snprintf(num, sizeof num, "%d", i + 1);
    xmlNodePtr part = xmlNewChild(root, NULL, BAD_CAST "Part", NULL);
    /* xmlNewTextChild escapes the content */
    ok = part != NULL && xmlNewTextChild(part, NULL, BAD_CAST "PartNumber", BAD_CAST num) &&
         xmlNewTextChild(part, NULL, BAD_CAST "ETag", BAD_CAST etags[i]);
  }
  xmlChar *mem = NULL;
  int size = 0;
  if (ok)
    xmlDocDumpMemory(doc, &mem, &size);
  xmlFreeDoc(doc);
  char *out = mem ? malloc((size_t)size + 1) : NULL;
  if (out != NULL) {
    memcpy(out, mem, (size_t)size);
    out[size] = 0;
    *len = (size_t)size;
  }
  xmlFree(mem);
  return out;
}
