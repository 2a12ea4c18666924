/* confine.c: the output root made on demand, folders opened without leaving the root
 * through a symbolic link (openat2, and the fallback walk that refuses every link), and a
 * stage refusing a target below a link out of the root, a file or a dangling link. Every
 * test works in its own mkdtemp root under /tmp. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmocka.h>

#include "fsutil.h"
#include "store/confine.h"
#include "store/stage.h"
#include "storetest.h"

/* ---- confinement -------------------------------------------------------------- */

static void test_open_root_creates(void **state) {
  kx_test_root *r = *state;
  char nested[512];
  snprintf(nested, sizeof nested, "%s/x/y/z", r->path);
  kx_error err;
  int fd = kx_confine_open_root(nested, &err);
  assert_true(fd >= 0);
  struct stat sb;
  assert_int_equal(fstat(fd, &sb), 0);
  assert_true(S_ISDIR(sb.st_mode));
  close(fd);
  /* again: it exists now */
  fd = kx_confine_open_root(nested, &err);
  assert_true(fd >= 0);
  close(fd);
  /* a root below a regular file cannot be made */
  kx_test_put_file(r->path, "plain", "x");
  snprintf(nested, sizeof nested, "%s/plain/sub", r->path);
  kx_error_clear(&err);
  assert_int_equal(kx_confine_open_root(nested, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
}

static void test_symlink_escape(void **state) {
  kx_test_root *r = *state;
  char outside[256];
  snprintf(outside, sizeof outside, "/tmp/kx-outside-XXXXXX");
  assert_non_null(mkdtemp(outside));
  kx_test_put_dir(r->path, "runs");
  kx_test_put_link(r->path, "esc", outside);      /* absolute, outside */
  kx_test_put_link(r->path, "runs/up", "../../"); /* relative, climbs out */
  char rel_out[300];
  snprintf(rel_out, sizeof rel_out, "../..%s", outside);
  kx_test_put_link(r->path, "runs/rel", rel_out); /* relative, lands in the outside folder */
  char *before = kx_test_snapshot(r->path, 0);
  const char *targets[] = {"esc/x.npz", "esc/new/x.npz", "runs/up/x.npz", "runs/rel/x.npz",
                           "runs/rel/deeper/x.npz"};
  for (int ow = 0; ow < 2; ow++) {
    for (size_t i = 0; i < sizeof targets / sizeof targets[0]; i++) {
      kx_stage st;
      kx_stage_init(&st, r->fd, ow, 0);
      kx_error err;
      kx_error_clear(&err);
      assert_int_equal(kx_stage_check(&st, targets[i], &err), -1);
      assert_int_equal(err.code, KX_E_BAD_PATH);
      assert_non_null(strstr(err.message, "leaves the output root through a symbolic link"));
      kx_error_clear(&err);
      assert_int_equal(kx_stage_open(&st, targets[i], &err), -1);
      assert_int_equal(err.code, KX_E_BAD_PATH);
      kx_stage_abort(&st);
      kx_stage_free(&st);
    }
  }
  /* the folder named in the message is the link */
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  kx_stage_check(&st, "esc/new/x.npz", &err);
  assert_non_null(strstr(err.message, "'esc'"));
  kx_stage_free(&st);
  /* nothing appeared outside, nothing changed inside */
  char *out_snap = kx_test_snapshot(outside, 0);
  assert_string_equal(out_snap, "");
  char *after = kx_test_snapshot(r->path, 0);
  assert_string_equal(before, after);
  /* kx_confine_open_dir refuses them in both modes */
  assert_int_equal(kx_confine_open_dir(r->fd, "esc", 0, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_int_equal(kx_confine_open_dir(r->fd, "runs/up", 0, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_int_equal(kx_confine_open_dir(r->fd, "esc", 1, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_int_equal(kx_confine_open_dir(r->fd, "..", 1, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_int_equal(kx_confine_open_dir(r->fd, "..", 0, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  free(before);
  free(after);
  free(out_snap);
  kx_test_rm_rf(outside);
}

static void test_symlink_inside(void **state) {
  kx_test_root *r = *state;
  kx_test_put_dir(r->path, "real");
  kx_test_put_dir(r->path, "other");
  kx_test_put_link(r->path, "link", "real");          /* relative, stays inside */
  kx_test_put_link(r->path, "other/back", "../real"); /* climbs up but stays inside */
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  assert_int_equal(kx_stage_check(&st, "link/a.npz", &err), 0);
  assert_int_equal(kx_stage_check(&st, "other/back/sub/b.npz", &err), 0);
  assert_int_equal(stage_write(&st, "link/a.npz", "A", &err), 0);
  assert_int_equal(stage_write(&st, "other/back/sub/b.npz", "B", &err), 0);
  assert_int_equal(kx_stage_commit(&st, &err), 0);
  kx_stage_free(&st);
  assert_true(kx_test_is_regular(r->path, "real/a.npz"));
  assert_true(kx_test_is_regular(r->path, "real/sub/b.npz"));
  /* the links are still links */
  char p[512];
  struct stat sb;
  kx_test_path(p, sizeof p, r, "link");
  assert_int_equal(lstat(p, &sb), 0);
  assert_true(S_ISLNK(sb.st_mode));
  /* openat2 follows it; the fallback walk refuses every link */
  int fd = kx_confine_open_dir(r->fd, "link", 0, &err);
  assert_true(fd >= 0);
  close(fd);
  fd = kx_confine_open_dir(r->fd, "real/sub", 1, &err);
  assert_true(fd >= 0);
  close(fd);
  fd = kx_confine_open_dir(r->fd, "", 1, &err);
  assert_true(fd >= 0);
  close(fd);
  kx_error_clear(&err);
  assert_int_equal(kx_confine_open_dir(r->fd, "link", 1, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_non_null(strstr(err.message, "symbolic link"));
  assert_int_equal(kx_confine_open_dir(r->fd, "other/back", 1, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  kx_test_put_file(r->path, "file", "x");
  assert_int_equal(kx_confine_open_dir(r->fd, "file", 1, &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_non_null(strstr(err.message, "not a folder"));
  assert_int_equal(kx_confine_open_dir(r->fd, "nope", 1, &err), -1);
  assert_int_equal(err.code, KX_E_IO_ERROR);
}

static void test_component_is_file(void **state) {
  kx_test_root *r = *state;
  kx_test_put_file(r->path, "file", "content");
  kx_test_put_dir(r->path, "d");
  kx_test_put_file(r->path, "d/f", "content");
  kx_test_put_link(r->path, "tofile", "file");
  char *before = kx_test_snapshot(r->path, 0);
  const char *targets[] = {"file/x.npz", "file/sub/x.npz", "d/f/x.npz", "tofile/x.npz"};
  for (size_t i = 0; i < sizeof targets / sizeof targets[0]; i++) {
    kx_stage st;
    kx_stage_init(&st, r->fd, 1, 0);
    kx_error err;
    kx_error_clear(&err);
    assert_int_equal(kx_stage_check(&st, targets[i], &err), -1);
    assert_int_equal(err.code, KX_E_BAD_PATH);
    assert_non_null(strstr(err.message, "not a folder"));
    kx_error_clear(&err);
    assert_int_equal(kx_stage_open(&st, targets[i], &err), -1);
    assert_int_equal(err.code, KX_E_BAD_PATH);
    kx_stage_abort(&st);
    kx_stage_free(&st);
  }
  char *after = kx_test_snapshot(r->path, 0);
  assert_string_equal(before, after);
  free(before);
  free(after);
}

static void test_dangling_link_folder(void **state) {
  kx_test_root *r = *state;
  kx_test_put_link(r->path, "dang", "missing");
  char *before = kx_test_snapshot(r->path, 0);
  kx_stage st;
  kx_stage_init(&st, r->fd, 0, 0);
  kx_error err;
  assert_int_equal(kx_stage_check(&st, "dang/x.npz", &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  assert_int_equal(kx_stage_open(&st, "dang/x.npz", &err), -1);
  assert_int_equal(err.code, KX_E_BAD_PATH);
  kx_stage_abort(&st);
  kx_stage_free(&st);
  char *after = kx_test_snapshot(r->path, 0);
  assert_string_equal(before, after);
  free(before);
  free(after);
}

int main(void) {
  const struct CMUnitTest tests[] = {
      cmocka_unit_test_setup_teardown(test_open_root_creates, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_symlink_escape, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_symlink_inside, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_component_is_file, kx_test_root_setup,
                                      kx_test_root_teardown),
      cmocka_unit_test_setup_teardown(test_dangling_link_folder, kx_test_root_setup,
                                      kx_test_root_teardown),
  };
  return cmocka_run_group_tests(tests, NULL, NULL);
}
