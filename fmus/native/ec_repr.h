/*
 * Messages as the Python FMUs write them: a bounded text buffer and Python's repr() of
 * str, float and lists of str, so that a native FMU refuses bad input with the very text
 * of the Python FMU (f"... got {value!r}", f"{path}: ... {names}").
 */
#ifndef EC_REPR_H
#define EC_REPR_H

#include <stddef.h>

/* a text being written into buf[size]: always NUL-terminated, cut at size - 1 bytes */
typedef struct {
    char *buf;
    size_t size;
    size_t len; /* bytes written so far (stops growing when the buffer is full) */
} ec_text;

/* start writing into buf[size] (size > 0): the text is "" */
ec_text ec_text_start(char *buf, size_t size);
/* append the NUL-terminated s / n bytes of s */
void ec_text_add(ec_text *text, const char *s);
void ec_text_addn(ec_text *text, const char *s, size_t n);
/* append the decimal digits of n (Python's str(int)) */
void ec_text_size(ec_text *text, size_t n);
/* append Python's repr() of the str whose UTF-8 bytes are s[n] */
void ec_text_repr(ec_text *text, const char *s, size_t n);
/* append Python's repr() of a float (shortest round-trip digits, "1e-05", "0.0", "nan") */
void ec_text_double(ec_text *text, double x);
/* Python's repr() of a float into out[size] (a whole text of its own) */
void ec_repr_float(double x, char *out, size_t size);
/* append Python's repr() of the list of str names[n] ("['t', 'v']") */
void ec_text_list(ec_text *text, const char *const *names, size_t n);

#endif
