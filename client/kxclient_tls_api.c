/* The TLS module's one exported symbol (kxclient_tls_module.h): its entry points. Built only
 * into kimodo-export-tls.so. */
#include "kxclient_tls_module.h"

__attribute__((visibility("default"))) const kx_tls_module kx_tls_module_api = {
    .head = {KX_TLS_MODULE_VERSION, sizeof(kx_tls_module)},
    .connect = kxc_tls_connect,
    .free = kxc_tls_free,
    .check_files = kxc_tls_check_files,
    .sendmsg = kxc_tls_sendmsg,
    .unsent = kxc_tls_unsent,
    .recv = kxc_tls_recv,
    .pending = kxc_tls_pending,
    .why = kxc_tls_why,
};
