/* Runs a fuzz target's LLVMFuzzerTestOneInput once on each input, without libFuzzer, so the
 * seed corpus and every regression input are replayed by ctest in the plain and ASan builds.
 * Arguments: files, or folders whose files (sorted, dot files skipped) are taken. A finding
 * aborts the program (FUZZ_CHECK, ASan, UBSan), which ctest reports as a failure. */
#include <dirent.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static int run_file(const char *path) {
  FILE *f = fopen(path, "rb");
  if (f == NULL) {
    perror(path);
    return -1;
  }
  uint8_t *buf = NULL;
  size_t len = 0, cap = 0;
  for (;;) {
    if (len == cap) {
      cap = cap ? cap * 2 : 65536;
      uint8_t *nb = realloc(buf, cap);
      if (nb == NULL) {
        fclose(f);
        free(buf);
        fprintf(stderr, "%s: out of memory\n", path);
        return -1;
      }
      buf = nb;
    }
    size_t n = fread(buf + len, 1, cap - len, f);
    len += n;
    if (n == 0)
      break;
  }
  int bad = ferror(f);
  fclose(f);
  if (bad) {
    free(buf);
    fprintf(stderr, "%s: read error\n", path);
    return -1;
  }
  /* an exact-size copy, as libFuzzer passes it, so over-reads are caught */
  uint8_t *exact = malloc(len ? len : 1);
  if (exact == NULL) {
    free(buf);
    return -1;
  }
  memcpy(exact, buf, len);
  free(buf);
  if (getenv("KX_FUZZ_VERBOSE") != NULL)
    fprintf(stderr, "%s (%zu bytes)\n", path, len);
  LLVMFuzzerTestOneInput(exact, len);
  free(exact);
  return 0;
}

static int cmp(const void *a, const void *b) {
  return strcmp(*(char *const *)a, *(char *const *)b);
}

/* Returns the number of inputs run, or -1. */
static int run_path(const char *path) {
  struct stat st;
  if (stat(path, &st) < 0) {
    perror(path);
    return -1;
  }
  if (!S_ISDIR(st.st_mode))
    return run_file(path) < 0 ? -1 : 1;
  DIR *d = opendir(path);
  if (d == NULL) {
    perror(path);
    return -1;
  }
  char **names = NULL;
  size_t n = 0, cap = 0;
  struct dirent *e;
  while ((e = readdir(d)) != NULL) {
    if (e->d_name[0] == '.')
      continue;
    if (n == cap) {
      cap = cap ? cap * 2 : 64;
      char **nn = realloc(names, cap * sizeof *names);
      if (nn == NULL)
        break;
      names = nn;
    }
    names[n] = strdup(e->d_name);
    if (names[n] != NULL)
      n++;
  }
  closedir(d);
  if (n > 0) /* qsort must not get NULL, even for 0 entries */
    qsort(names, n, sizeof *names, cmp);
  int count = 0;
  for (size_t i = 0; i < n; i++) {
    char full[4096];
    snprintf(full, sizeof full, "%s/%s", path, names[i]);
    int r = run_path(full);
    if (r < 0)
      count = -1;
    else if (count >= 0)
      count += r;
    free(names[i]);
  }
  free(names);
  return count;
}

int main(int argc, char **argv) {
  int total = 0, failed = 0;
  for (int i = 1; i < argc; i++) {
    int r = run_path(argv[i]);
    if (r < 0)
      failed = 1;
    else
      total += r;
    printf("%s: %d inputs\n", argv[i], r < 0 ? 0 : r);
  }
  printf("replayed %d inputs, no finding\n", total);
  return failed ? 1 : 0;
}
