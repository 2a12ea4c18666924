/* The heap convert's jobs allocate from: one arena, in transparent huge pages where the
 * kernel gives them (convert_heap.c says why). */
#ifndef KX_CONVERT_HEAP_H
#define KX_CONVERT_HEAP_H

/* Before the inputs are walked and the jobs start. Nothing to undo on failure: convert
 * then allocates as before. Returns 1 when a huge-page region was advised. */
int kx_convert_heap_start(void);
/* Once the jobs are done: gives back what kx_convert_heap_start held. */
void kx_convert_heap_end(void);

#endif
