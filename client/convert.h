/* kimodo-export convert: files of any Kimodo format to others, in process (no daemon). */
#ifndef KX_CONVERT_H
#define KX_CONVERT_H

extern const char kx_convert_usage[];
/* argv[0] is "convert". Exit status: 0 every input converted, 1 usage or local error,
 * 2 some input failed. */
int kx_cli_convert(int argc, char **argv);

#endif
