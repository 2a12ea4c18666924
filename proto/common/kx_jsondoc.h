/* Building a JSON document to write into a file (glTF's JSON chunk): objects, arrays,
 * numbers and strings added under a parent, printed once. It remembers a failed
 * allocation instead of dropping the item, so the caller checks once, at print. The
 * printing is cJSON's; this header keeps cJSON out of the engine's code. */
#ifndef KX_JSONDOC_H
#define KX_JSONDOC_H

typedef struct kx_jdoc kx_jdoc;
typedef struct kx_jval kx_jval; /* an object or an array inside the document */

kx_jdoc *kx_jdoc_new(void);        /* NULL when out of memory */
kx_jval *kx_jdoc_root(kx_jdoc *d); /* the top-level object */
/* Each adds under parent: with a key when parent is an object, appended when it is an array
 * (key NULL). A NULL parent (an earlier failure) is recorded as a failure too. */
kx_jval *kx_jdoc_object(kx_jdoc *d, kx_jval *parent, const char *key);
kx_jval *kx_jdoc_array(kx_jdoc *d, kx_jval *parent, const char *key);
void kx_jdoc_number(kx_jdoc *d, kx_jval *parent, const char *key, double v);
void kx_jdoc_string(kx_jdoc *d, kx_jval *parent, const char *key, const char *v);
int kx_jdoc_size(const kx_jval *v); /* items of an array or object (0 for NULL) */
/* JSON text printed earlier (kx_jdoc_print_value), added as it is: a part of a document
 * that does not change is printed once and copied after. json must outlive the print. */
void kx_jdoc_raw(kx_jdoc *d, kx_jval *parent, const char *key, const char *json);
kx_jval *kx_jdoc_item(const kx_jval *array, int i); /* the i-th item, NULL when none */
/* One object or array of a document as compact text, as kx_jdoc_print prints it there;
 * NULL when out of memory. Free it with kx_jdoc_free_text. */
char *kx_jdoc_print_value(const kx_jval *v);
/* The document as compact JSON text (free it with kx_jdoc_free_text), NULL when any
 * allocation failed. */
char *kx_jdoc_print(kx_jdoc *d);
void kx_jdoc_free_text(char *text);
void kx_jdoc_free(kx_jdoc *d);

#endif
