/* A byte count as flags and configuration files give it: digits with an optional K, M or G
 * suffix (either case, powers of 1024). One rule for the daemon and the CLI. */
#ifndef KX_SIZE_H
#define KX_SIZE_H

#include <stdint.h>

/* 0 and *out set when s is such a count within [lo, hi]; -1 otherwise. */
int kx_parse_size(const char *s, uint64_t lo, uint64_t hi, uint64_t *out);

#endif
