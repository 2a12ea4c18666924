/* Loading one of the programs' optional modules (kimodo-export-s3.so, kimodo-export-tls.so):
 * the libraries they link are loaded only when a path or address needs them, so a program
 * that never uses them starts without them. A module exports one table whose first member
 * is a kx_module_head. */
#ifndef KX_COMMON_MODULE_H
#define KX_COMMON_MODULE_H

#include <limits.h>
#include <pthread.h>
#include <stddef.h>

typedef struct kx_module_head {
  int version; /* bumped when a member of the table changes; another version is refused */
  size_t size; /* sizeof the table where the module was built */
} kx_module_head;

/* One module a program may load: where and what, then what loading it gave. */
typedef struct kx_module_slot {
  const char *installed; /* absolute, or relative to the program's folder */
  const char *built;     /* relative to the program's folder in the build tree */
  const char *symbol;    /* its table, whose head must be version and size */
  int version;
  size_t size;
  pthread_mutex_t lock;
  int tried;
  const void *api;
  char why[PATH_MAX + 512]; /* when api is NULL: the path tried and the reason */
} kx_module_slot;

#define KX_MODULE_SLOT(installed, built, symbol, version, size)                                  \
  {                                                                                              \
    (installed), (built), (symbol), (version), (size), PTHREAD_MUTEX_INITIALIZER, 0, NULL, { 0 } \
  }

/* The slot's table, loaded on the first call (at installed, else at built): NULL with
 * slot->why (the installed path's reason, or the module's when it loaded but is not of this
 * build). Thread-safe; a module is never closed, its libraries may keep global state. */
const void *kx_module_get(kx_module_slot *slot);

#endif
