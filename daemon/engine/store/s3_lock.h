/* Holding an S3 output root: a lease object per held prefix, all of a bucket's under
 * KX_S3_LOCK_AREA, so that a daemon starting on a prefix sees every other holder in one
 * listing. A prefix equal to, inside or around a held one is refused at start, naming the
 * other root, before anything is deleted or aborted.
 *
 * The lease: the object names its holder (host, boot id, pid and the process's start
 * time; the boot is the host's boot id and pid namespace) and is rewritten every KX_S3_LEASE_S / 4 seconds with a conditional PUT (If-Match
 * its last ETag). A lease is stale, and may be taken over, when the server's clock says it
 * was not rewritten for KX_S3_LEASE_S, or at once when its holder ran on this host and
 * that process is gone (a restart after kill -9). Taking is a conditional PUT too
 * (If-None-Match: * or If-Match the stale ETag) and then a second listing: of two daemons
 * starting on nested prefixes at once, at least one sees the other and gives way. */
#ifndef KX_STORE_S3_LOCK_H
#define KX_STORE_S3_LOCK_H

#include "common/kx_error.h"
#include "store/s3_config.h"

#define KX_S3_LOCK_AREA ".kimodo-exportd/locks/"
#define KX_S3_LEASE_S 60

typedef struct kx_s3_lock kx_s3_lock;

/* Takes the lease for cfg's prefix: 0 held; -1 refused (io_error naming the other root);
 * -2 the server could not be asked (io_error, unauthorized). */
int kx_s3_lock_take(const kx_s3_config *cfg, kx_s3_lock **out, kx_error *err);
/* 1 once another holder took the lease over (it was not renewed in time). */
int kx_s3_lock_lost(kx_s3_lock *l);
void kx_s3_lock_set_credentials(kx_s3_lock *l, const kx_s3_credentials *cred);
/* Stops renewing and deletes the lease object. */
void kx_s3_lock_release(kx_s3_lock *l);

#endif
