/* kimodo-export convert: files of any Kimodo format to others, in process (no daemon). */
#ifndef KX_CONVERT_H
#define KX_CONVERT_H

#include <stdio.h>

extern const char kx_convert_usage[];
/* The request options convert takes, with its defaults (for --help and the man page). */
void kx_convert_request_usage(FILE *f);
/* argv[0] is "convert". Exit status: 0 every input converted, 1 usage or local error,
 * 2 some input failed. */
int kx_cli_convert(int argc, char **argv);

#endif
