/* The S3 module's one exported symbol (s3_module.h): its entry points. Built only into
 * kimodo-export-s3.so. */
#include "store/s3_module.h"

__attribute__((visibility("default"))) const kx_s3_module kx_s3_module_api = {
    .head = {KX_S3_MODULE_VERSION, sizeof(kx_s3_module)},
    .store_open = kx_store_s3_open,
    .store_set_credentials = kx_store_s3_set_credentials,
    .reader_open = kx_s3_reader_open,
    .reader_close = kx_s3_reader_close,
    .list = kx_s3_list,
    .get = kx_s3_get,
};
