/* What a connection does with a frame: judges its header before any payload memory is
 * taken (token, --max-elements, the --max-inflight budget), answers ping and stats at
 * once, hands a complete export to the worker pool and builds its reply. */
#ifndef KX_DISPATCH_H
#define KX_DISPATCH_H

#include "conn_internal.h"

/* A frame's header is complete (the decoder waits in HEADER_READY): parse and judge it,
 * then answer it, queue it for the budget, or start reading its payload. */
void kx_dispatch_header(kx_conn *c);
/* The admitted export's payload (c->rx) is complete: hand it to the pool. */
void kx_dispatch_payload(kx_conn *c);

#endif
