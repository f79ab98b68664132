/*
 * What every C test host needs whatever its FMI version: failing with a message, reading a
 * file, and an XML attribute of a modelDescription. Included by fmi2_host_common.h (the FMI
 * 2.0 hosts) and fmi3_host.c (a header of definitions, not a library).
 */
#ifndef HOST_UTIL_H
#define HOST_UTIL_H
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void fail(const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    printf("FAIL ");
    vprintf(fmt, args);
    printf("\n");
    va_end(args);
    exit(1);
}

static char *slurp(const char *path) {
    FILE *f = fopen(path, "rb");
    if (!f) fail("cannot open %s", path);
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *buf = malloc((size_t)n + 1);
    if (fread(buf, 1, (size_t)n, f) != (size_t)n) fail("cannot read %s", path);
    buf[n] = '\0';
    fclose(f);
    return buf;
}

/* attribute `name` between `start` and `end` (NULL: none) into `out` */
static int attribute(const char *start, const char *end, const char *name, char *out, size_t size) {
    char pattern[64];
    snprintf(pattern, sizeof pattern, " %s=\"", name);
    const char *p = strstr(start, pattern);
    if (!p || !end || p > end) return 0;
    p += strlen(pattern);
    const char *q = strchr(p, '"');
    size_t n = (size_t)(q - p) < size - 1 ? (size_t)(q - p) : size - 1;
    memcpy(out, p, n);
    out[n] = '\0';
    return 1;
}
#endif
