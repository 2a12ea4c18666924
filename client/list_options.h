/* kimodo-export --list-options: the format table (formats and their options) and the
 * request-option table as one JSON document, for the checks that hold the documents, the
 * completion and the Python client to the tables (tests/integration/test_option_tables.py). */
#ifndef KX_LIST_OPTIONS_H
#define KX_LIST_OPTIONS_H

#include <stdio.h>

/* Writes the document to f; 0, or -1 when out of memory. */
int kx_list_options(FILE *f);

#endif
