/* A connection's timeouts, on its one timer: --frame-timeout (a started frame must
 * complete; the clock runs only while the daemon reads), --idle-timeout (nothing in flight
 * and nothing received) and the same limit for replies the client does not read. */
#ifndef KX_TIMEOUTS_H
#define KX_TIMEOUTS_H

#include "conn_internal.h"

/* Brings the clocks up to date after any change and sets the timer for the nearest
 * deadline (or stops it). */
void kx_timeouts_watch(kx_conn *c);
/* Bytes arrived: the idle clock restarts. */
void kx_timeouts_input(kx_conn *c);

#endif
