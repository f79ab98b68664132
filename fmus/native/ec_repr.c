/* Messages as the Python FMUs write them (ec_repr.h). */
#include "ec_repr.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

ec_text ec_text_start(char *buf, size_t size)
{
    ec_text text;
    text.buf = buf;
    text.size = size;
    text.len = 0;
    if (size > 0)
        buf[0] = '\0';
    return text;
}

void ec_text_addn(ec_text *text, const char *s, size_t n)
{
    size_t room;
    if (text->size == 0 || text->len + 1 >= text->size)
        return;
    room = text->size - 1 - text->len;
    if (n > room)
        n = room;
    memcpy(text->buf + text->len, s, n);
    text->len += n;
    text->buf[text->len] = '\0';
}

void ec_text_add(ec_text *text, const char *s)
{
    ec_text_addn(text, s, strlen(s));
}

void ec_text_size(ec_text *text, size_t n)
{
    char digits[32];
    size_t i = sizeof digits;
    do {
        digits[--i] = (char)('0' + n % 10);
        n /= 10;
    } while (n > 0);
    ec_text_addn(text, digits + i, sizeof digits - i);
}

void ec_text_repr(ec_text *text, const char *s, size_t n)
{
    /* Python quotes with ' unless the text has a ' and no " */
    char quote = '\'';
    size_t i;
    if (memchr(s, '\'', n) != NULL && memchr(s, '"', n) == NULL)
        quote = '"';
    ec_text_addn(text, &quote, 1);
    for (i = 0; i < n; i++) {
        unsigned char c = (unsigned char)s[i];
        char escaped[8];
        if (c == '\\' || c == (unsigned char)quote) {
            escaped[0] = '\\';
            escaped[1] = (char)c;
            ec_text_addn(text, escaped, 2);
        } else if (c == '\t') {
            ec_text_add(text, "\\t");
        } else if (c == '\n') {
            ec_text_add(text, "\\n");
        } else if (c == '\r') {
            ec_text_add(text, "\\r");
        } else if (c < 0x20 || c == 0x7f) {
            snprintf(escaped, sizeof escaped, "\\x%02x", c);
            ec_text_add(text, escaped);
        } else {
            ec_text_addn(text, (const char *)&s[i], 1); /* UTF-8 passes through (printable) */
        }
    }
    ec_text_addn(text, &quote, 1);
}

/* the shortest decimal digits of finite x != 0 that read back as x, and its exponent:
   |x| = 0.d1 d2 ... * 10^decpt (as David Gay's dtoa mode 0, which Python's repr uses) */
static size_t shortest_digits(double x, char *digits, int *decpt)
{
    char buf[64];
    size_t n = 0;
    int precision, exponent = 0;
    const char *p;
    for (precision = 1; precision <= 17; precision++) {
        snprintf(buf, sizeof buf, "%.*e", precision - 1, x);
        if (strtod(buf, NULL) == x)
            break; /* both in the current locale: the round trip holds whatever its decimal point */
    }
    for (p = buf; *p != '\0' && *p != 'e'; p++)
        if (*p >= '0' && *p <= '9')
            digits[n++] = *p;
    if (*p == 'e')
        exponent = atoi(p + 1);
    while (n > 1 && digits[n - 1] == '0')
        n--;
    digits[n] = '\0';
    *decpt = exponent + 1;
    return n;
}

void ec_text_double(ec_text *text, double x)
{
    char digits[32];
    int decpt, i;
    size_t n;
    if (isnan(x)) {
        ec_text_add(text, "nan");
        return;
    }
    if (signbit(x))
        ec_text_add(text, "-");
    x = fabs(x);
    if (isinf(x)) {
        ec_text_add(text, "inf");
        return;
    }
    if (x == 0.0) {
        ec_text_add(text, "0.0");
        return;
    }
    n = shortest_digits(x, digits, &decpt);
    if (decpt <= -4 || decpt > 16) { /* float_repr_style 'short', format code 'r' */
        char exponent[16];
        ec_text_addn(text, digits, 1);
        if (n > 1) {
            ec_text_add(text, ".");
            ec_text_addn(text, digits + 1, n - 1);
        }
        snprintf(exponent, sizeof exponent, "e%c%02d", decpt - 1 < 0 ? '-' : '+', abs(decpt - 1));
        ec_text_add(text, exponent);
    } else if (decpt <= 0) {
        ec_text_add(text, "0.");
        for (i = 0; i < -decpt; i++)
            ec_text_add(text, "0");
        ec_text_addn(text, digits, n);
    } else if ((size_t)decpt < n) {
        ec_text_addn(text, digits, (size_t)decpt);
        ec_text_add(text, ".");
        ec_text_addn(text, digits + decpt, n - (size_t)decpt);
    } else {
        ec_text_addn(text, digits, n);
        for (i = (int)n; i < decpt; i++)
            ec_text_add(text, "0");
        ec_text_add(text, ".0");
    }
}

void ec_text_list(ec_text *text, const char *const *names, size_t n)
{
    size_t i;
    ec_text_add(text, "[");
    for (i = 0; i < n; i++) {
        if (i > 0)
            ec_text_add(text, ", ");
        ec_text_repr(text, names[i], strlen(names[i]));
    }
    ec_text_add(text, "]");
}

void ec_repr_float(double x, char *out, size_t size)
{
    ec_text text = ec_text_start(out, size);
    ec_text_double(&text, x);
}
