/* Reading the small files an operator names (token file, config file): never blocking on a
 * FIFO, never reading a device or an endless file. */
#ifndef KX_COMMON_FILE_H
#define KX_COMMON_FILE_H

#include <stddef.h>
#include <sys/types.h>

#include "common/kx_error.h"

/* Opens path read-only and close-on-exec. Refuses (io_error, message "WHAT PATH: ...")
 * anything but a regular file; O_NONBLOCK so that opening a FIFO nobody writes returns at
 * once (the daemon reads these on its loop thread at SIGHUP). Returns the fd or -1. */
int kx_file_open_regular(const char *path, const char *what, kx_error *err);

/* Reads up to cap bytes, stopping early at end of file, or with stop_at_newline once a '\n'
 * has arrived. Returns the count, or -1 with errno set. */
ssize_t kx_file_read_upto(int fd, char *buf, size_t cap, int stop_at_newline);

#endif
