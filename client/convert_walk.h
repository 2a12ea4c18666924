/* Inputs of `kimodo-export convert`: files and folders (walked recursively, sorted). */
#ifndef KX_CONVERT_WALK_H
#define KX_CONVERT_WALK_H

#include "common/kx_error.h"

typedef struct kx_input {
  char *path; /* as opened */
  char *stem; /* output stem: the name (or the path under its folder) without extension */
} kx_input;

typedef struct kx_inputs {
  int n, cap;
  kx_input *v;
} kx_inputs;

int kx_inputs_collect(kx_inputs *in, char **args, int n, kx_error *err);
void kx_inputs_free(kx_inputs *in);

#endif
