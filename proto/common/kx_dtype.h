/* The array vocabulary shared by the wire, the engine and the client: numpy dtype strings
 * and the bounds every array description obeys. */
#ifndef KX_DTYPE_H
#define KX_DTYPE_H

#include <stddef.h>
#include <stdint.h>

#define KX_MAX_DIMS 8
#define KX_NAME_MAX 64 /* array names, NUL included */

/* FLT_MAX plus half an ulp: the smallest magnitude of a double that rounds (to nearest, ties
 * to even) to infinity as float32. Below it a double is stored as the nearest float32,
 * FLT_MAX included; tiny values underflow to subnormals or 0, as a float32 cast does. */
#define KX_F32_ROUNDS_TO_INF 0x1.ffffffp127

/* The dtypes a motion array may have on the wire. */
typedef enum kx_dtype { KX_DT_F4, KX_DT_F8, KX_DT_B1, KX_DT_U1, KX_DT_COUNT } kx_dtype;

size_t kx_dtype_size(kx_dtype dt);      /* 0 for out-of-range values */
const char *kx_dtype_name(kx_dtype dt); /* "<f4", ...; NULL for out-of-range values */
/* The wire dtype of that name; KX_DT_COUNT when it is not one. */
kx_dtype kx_dtype_from_name(const char *name);

/* Item size of a simple numpy dtype string (byte order '<' '>' '|' '=', kind one of
 * "biufcUSV", size without leading zeros: "<f4" 4, "|b1" 1, "<U7" 28); 0 when the string is
 * not one. Callers decide which of these they accept. */
size_t kx_descr_itemsize(const char *descr);

/* itemsize x product(shape) in *bytes. A 0 anywhere in the shape makes it 0 whatever the
 * other dimensions; otherwise returns -1 when the product does not fit 64 bits. */
int kx_shape_bytes(int ndim, const uint64_t *shape, uint64_t itemsize, uint64_t *bytes);

#endif
