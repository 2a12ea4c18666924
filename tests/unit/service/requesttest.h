/* The request-parser tests' helpers: a valid export header (the protocol's example), a
 * copy of it with one field set or removed, and parsing it to an expected result. */
#ifndef KX_TEST_REQUESTTEST_H
#define KX_TEST_REQUESTTEST_H

#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>
#include <cJSON.h>

#include "request.h"

/* The protocol example, with consistent offsets: [2,150,30,...] float32 + bool contacts. */
#define POSED_BYTES (2u * 150 * 30 * 3 * 4) /* 108000 */
#define GROT_BYTES (2u * 150 * 30 * 9 * 4)  /* 324000 */
#define FC_BYTES (2u * 150 * 4)             /* 1200 */
#define PAYLOAD (POSED_BYTES + GROT_BYTES + FC_BYTES)

static const char *const BASE =
    "{\"op\":\"export\",\"id\":\"gen-42\",\"skeleton\":\"somaskel30\","
    "\"fps\":30,\"output\":\"runs/walk\",\"formats\":[\"npz\",\"bvh\"],"
    "\"overwrite\":false,\"compress\":false,\"token\":\"s3cret\","
    "\"arrays\":{"
    "\"posed_joints\":{\"dtype\":\"<f4\",\"shape\":[2,150,30,3],\"offset\":0},"
    "\"global_rot_mats\":{\"dtype\":\"<f4\",\"shape\":[2,150,30,3,3],\"offset\":108000},"
    "\"foot_contacts\":{\"dtype\":\"|b1\",\"shape\":[2,150,4],\"offset\":432000}}}";

/* Where the raw value text goes: cJSON cannot print 1e999 or -0 as written. */
#define MARK "@@RAW@@"

/* Parses the template, sets (value != NULL) or deletes the dotted path, prints it with
 * the raw value text spliced in. */
static inline char *mutate(const char *base, const char *path, const char *value) {
  cJSON *root = cJSON_Parse(base);
  assert_non_null(root);
  if (path != NULL) {
    char buf[256];
    snprintf(buf, sizeof buf, "%s", path);
    cJSON *obj = root;
    char *key = buf, *dot;
    while ((dot = strchr(key, '.')) != NULL) {
      *dot = '\0';
      cJSON *next = cJSON_GetObjectItemCaseSensitive(obj, key);
      if (next == NULL)
        next = cJSON_AddObjectToObject(obj, key);
      obj = next;
      key = dot + 1;
    }
    cJSON_DeleteItemFromObjectCaseSensitive(obj, key);
    if (value != NULL)
      cJSON_AddStringToObject(obj, key, MARK);
  }
  char *text = cJSON_PrintUnformatted(root);
  cJSON_Delete(root);
  if (value != NULL && path != NULL) {
    char *m = strstr(text, "\"" MARK "\"");
    assert_non_null(m);
    size_t pre = (size_t)(m - text), ml = strlen(MARK) + 2;
    char *out = malloc(strlen(text) - ml + strlen(value) + 1);
    memcpy(out, text, pre);
    strcpy(out + pre, value);
    strcat(out, m + ml);
    cJSON_free(text);
    return out;
  }
  char *out = strdup(text);
  cJSON_free(text);
  return out;
}

/* Parses exactly strlen(json) bytes from a buffer with no NUL after them (ASan catches an
 * over-read). */
static inline int parse(const char *json, uint64_t payload, kx_request *req, kx_error *err) {
  size_t n = strlen(json);
  char *exact = malloc(n ? n : 1);
  memcpy(exact, json, n);
  kx_error_clear(err);
  int rc = kx_request_parse(exact, n, payload, req, err);
  free(exact);
  return rc;
}

static kx_request req; /* large; one per test program is enough */

static inline void expect_ok(const char *json, uint64_t payload) {
  kx_error err;
  int rc = parse(json, payload, &req, &err);
  if (rc != 0)
    fail_msg("unexpected %s: %s\n  for %s", kx_code_name(err.code), err.message, json);
}

static inline void expect_err(const char *json, uint64_t payload, kx_code code,
                              const char *needle) {
  kx_error err;
  int rc = parse(json, payload, &req, &err);
  if (rc != -1 || err.code != code || strstr(err.message, needle) == NULL)
    fail_msg("want %s containing '%s', got rc %d %s: '%s'\n  for %s", kx_code_name(code), needle,
             rc, kx_code_name(err.code), err.message, json);
}

/* Mutates BASE at path and expects the given error. */
static inline void expect_mut(const char *path, const char *value, kx_code code,
                              const char *needle) {
  char *j = mutate(BASE, path, value);
  expect_err(j, PAYLOAD, code, needle);
  free(j);
}

/* The payload has room after the template's arrays for an added one at offset PAYLOAD. */
static inline void expect_mut_ok(const char *path, const char *value) {
  char *j = mutate(BASE, path, value);
  expect_ok(j, PAYLOAD + 4096);
  free(j);
}

#endif
