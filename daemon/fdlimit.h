/* The open-files limit (RLIMIT_NOFILE) against what the daemon may hold: its connections
 * (max-connections), the metrics front's (metrics-max-connections) and a reserve for
 * listeners, workers' files and S3 sockets. */
#ifndef KX_FDLIMIT_H
#define KX_FDLIMIT_H

#include "config.h"

/* The descriptors cfg may hold at once. */
unsigned long kx_fdlimit_need(const kx_config *cfg);
/* Raises the soft limit towards the hard one as far as cfg needs (the loop and
 * libmicrohttpd poll with epoll, so the 1024 kept for select() does not apply), and logs a
 * warning naming both when it still falls short. */
void kx_fdlimit_fit(const kx_config *cfg);

#endif
