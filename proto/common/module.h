/* Loading one of the programs' optional modules (kimodo-export-s3.so, kimodo-export-tls.so):
 * the libraries they link are loaded only when a path or address needs them, so a program
 * that never uses them starts without them. A module exports one table whose first member
 * is a kx_module_head. */
#ifndef KX_COMMON_MODULE_H
#define KX_COMMON_MODULE_H

#include <stddef.h>

typedef struct kx_module_head {
  int version; /* bumped when a member of the table changes; another version is refused */
  size_t size; /* sizeof the table where the module was built */
} kx_module_head;

/* The table `symbol` of the module at installed (absolute, or relative to the program's
 * folder), else at built (relative to the program's folder in the build tree): its head
 * checked against version and size. NULL with why (the installed path's reason, or the
 * module's when it loaded but is not of this build). Never closed: its libraries may keep
 * global state. Not thread-safe: call it once (pthread_once). */
const void *kx_module_load(const char *installed, const char *built, const char *symbol,
                           int version, size_t size, char *why, size_t cap);

#endif
