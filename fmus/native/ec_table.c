/* Headed numeric CSV tables (ec_table.h), following components/tables.py function by function. */
#include "ec_table.h"

#include "ec_repr.h"

#include <errno.h>
#include <locale.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#ifdef _WIN32
#include <wchar.h>
#include <windows.h>
typedef struct _stat64 ec_stat_t;

/* FMI strings are UTF-8, the narrow Windows file functions take the ANSI code page: a path
   that is valid UTF-8 goes to the wide ones (else as it is, to the narrow ones) */
static wchar_t *wide_path(const char *path)
{
    int n = MultiByteToWideChar(CP_UTF8, MB_ERR_INVALID_CHARS, path, -1, NULL, 0);
    wchar_t *wide = n > 0 ? malloc((size_t)n * sizeof *wide) : NULL;
    if (wide != NULL && MultiByteToWideChar(CP_UTF8, MB_ERR_INVALID_CHARS, path, -1, wide, n) != n) {
        free(wide);
        wide = NULL;
    }
    return wide;
}

static int ec_stat(const char *path, ec_stat_t *info)
{
    wchar_t *wide = wide_path(path);
    int status = wide != NULL ? _wstat64(wide, info) : _stat64(path, info);
    free(wide);
    return status;
}

static FILE *open_binary(const char *path)
{
    wchar_t *wide = wide_path(path);
    FILE *stream = wide != NULL ? _wfopen(wide, L"rb") : fopen(path, "rb");
    free(wide);
    return stream;
}
#else
typedef struct stat ec_stat_t;
#define ec_stat stat
#define open_binary(path) fopen(path, "rb")
#endif
#ifndef S_ISREG
#define S_ISREG(mode) (((mode) & S_IFMT) == S_IFREG)
#endif

/* tables.SHOWN_BYTES: longest part of a bad field quoted in a message */
#define SHOWN_BYTES 40

/* a part of the file's bytes (not NUL-terminated: the file may hold NULs) */
typedef struct {
    const char *p;
    size_t n;
} span;

typedef struct {
    const char *path;
    char *message;
    size_t size;
} reader;

static int fail_text(const reader *r, const char *what)
{
    ec_text text = ec_text_start(r->message, r->size);
    ec_text_add(&text, r->path);
    ec_text_add(&text, ": ");
    ec_text_add(&text, what);
    return -1;
}

/* _read_bytes: the whole file into *data (malloc'ed, *n bytes) */
static int read_bytes(const reader *r, char **data, size_t *n)
{
    ec_stat_t info;
    FILE *stream;
    size_t capacity = 0, length = 0;
    char *buf = NULL;
    *data = NULL;
    *n = 0;
    errno = 0;
    if (ec_stat(r->path, &info) != 0) {
        if (errno == ENOENT)
            return fail_text(r, "file not found");
        goto os_error;
    }
    if (!S_ISREG(info.st_mode))
        return fail_text(r, "not a regular file");
    stream = open_binary(r->path);
    if (stream == NULL)
        goto os_error;
    for (;;) { /* read to the end, whatever the size stat gave (the file may change) */
        size_t got;
        if (length == capacity) {
            size_t more = capacity < 65536 ? 65536 : capacity;
            char *grown;
            if (capacity > SIZE_MAX / 2 || (grown = realloc(buf, capacity + more)) == NULL) {
                free(buf);
                fclose(stream);
                return fail_text(r, "cannot read (out of memory)");
            }
            buf = grown;
            capacity += more;
        }
        got = fread(buf + length, 1, capacity - length, stream);
        length += got;
        if (got == 0) {
            if (ferror(stream)) {
                int code = errno;
                free(buf);
                fclose(stream);
                errno = code;
                goto os_error;
            }
            break;
        }
    }
    fclose(stream);
    *data = buf;
    *n = length;
    return 0;
os_error: {
        ec_text text = ec_text_start(r->message, r->size);
        ec_text_add(&text, r->path);
        ec_text_add(&text, ": cannot read (");
        ec_text_add(&text, strerror(errno));
        ec_text_add(&text, ")");
        return -1;
    }
}

/* the next line of [*at, end): its bytes without "\n" and one "\r" before it; *at moves to
   the next line, or to NULL after the last one (the text after the last "\n", maybe empty) */
static span next_line(const char **at, const char *end)
{
    span line;
    const char *newline = memchr(*at, '\n', (size_t)(end - *at));
    line.p = *at;
    line.n = (size_t)((newline != NULL ? newline : end) - *at);
    *at = newline != NULL ? newline + 1 : NULL;
    if (line.n > 0 && line.p[line.n - 1] == '\r')
        line.n--;
    return line;
}

static int is_blank(span line)
{
    size_t i;
    for (i = 0; i < line.n; i++)
        if (line.p[i] != ' ' && line.p[i] != '\t')
            return 0;
    return 1;
}

/* _fields, one at a time: the field starting at *at within line (stripped, quotes removed);
   *at moves past its comma, or to NULL after the last field */
static span next_field(span line, const char **at)
{
    const char *end = line.p + line.n;
    const char *comma = memchr(*at, ',', (size_t)(end - *at));
    const char *stop = comma != NULL ? comma : end;
    span field;
    field.p = *at;
    while (field.p < stop && (*field.p == ' ' || *field.p == '\t'))
        field.p++;
    while (stop > field.p && (stop[-1] == ' ' || stop[-1] == '\t'))
        stop--;
    field.n = (size_t)(stop - field.p);
    if (field.n >= 2 && field.p[0] == '"' && field.p[field.n - 1] == '"') {
        field.p++;
        field.n -= 2;
    }
    *at = comma != NULL ? comma + 1 : NULL;
    return field;
}

static size_t count_fields(span line)
{
    size_t n = 1, i;
    for (i = 0; i < line.n; i++)
        n += line.p[i] == ',';
    return n;
}

/* _text: a field as Python has it (bytes outside ASCII, and NUL, as the four characters \xNN) */
static char *field_text(span field)
{
    char *out = malloc(4 * field.n + 1), *q = out;
    size_t i;
    if (out == NULL)
        return NULL;
    for (i = 0; i < field.n; i++) {
        unsigned char c = (unsigned char)field.p[i];
        if (c != 0 && c < 0x80) {
            *q++ = (char)c;
        } else {
            snprintf(q, 5, "\\x%02x", c);
            q += 4;
        }
    }
    *q = '\0';
    return out;
}

static int in_list(const char *name, const char *const *list)
{
    for (; list != NULL && *list != NULL; list++)
        if (strcmp(name, *list) == 0)
            return 1;
    return 0;
}

static size_t list_length(const char *const *list)
{
    size_t n = 0;
    while (list != NULL && list[n] != NULL)
        n++;
    return n;
}

static int check_columns(const reader *r, char **cols, size_t n_cols, const char *const *first,
                         const char *const *allowed, const char *const *required)
{
    ec_text text = ec_text_start(r->message, r->size);
    size_t j, k, n_unknown = 0;
    const char **unknown;
    ec_text_add(&text, r->path);
    ec_text_add(&text, ": ");
    if (!in_list(cols[0], first)) {
        ec_text_add(&text, "first column must be one of ");
        ec_text_list(&text, first, list_length(first));
        ec_text_add(&text, ", got ");
        ec_text_list(&text, (const char *const *)cols, 1);
        return -1;
    }
    unknown = malloc(n_cols * sizeof *unknown);
    if (unknown == NULL)
        return fail_text(r, "cannot read (out of memory)");
    for (j = 1; j < n_cols; j++)
        if (!in_list(cols[j], allowed))
            unknown[n_unknown++] = cols[j];
    if (n_unknown > 0) {
        ec_text_add(&text, "unknown column(s) ");
        ec_text_list(&text, unknown, n_unknown);
        ec_text_add(&text, ", expected some of ");
        ec_text_list(&text, allowed, list_length(allowed));
        free(unknown);
        return -1;
    }
    free(unknown);
    for (j = 1; j < n_cols; j++)
        for (k = 0; k < j; k++)
            if (strcmp(cols[j], cols[k]) == 0) {
                ec_text_add(&text, "column ");
                ec_text_repr(&text, cols[j], strlen(cols[j]));
                ec_text_add(&text, " appears twice");
                return -1;
            }
    for (; required != NULL && *required != NULL; required++) {
        for (j = 0; j < n_cols && strcmp(cols[j], *required) != 0; j++)
            ;
        if (j == n_cols) {
            ec_text_add(&text, "missing column ");
            ec_text_repr(&text, *required, strlen(*required));
            ec_text_add(&text, " (have ");
            ec_text_list(&text, (const char *const *)cols, n_cols);
            ec_text_add(&text, ")");
            return -1;
        }
    }
    return 0;
}

/* the ASCII digits from s[*i] on (of n bytes): *i moves past them, returns how many */
static size_t skip_digits(const char *s, size_t n, size_t *i)
{
    size_t start = *i;
    while (*i < n && s[*i] >= '0' && s[*i] <= '9')
        ++*i;
    return *i - start;
}

/* tables._NUMBER: [+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)? over the whole field */
static int is_number(span field)
{
    const char *s = field.p;
    size_t n = field.n, i = 0, digits;
    if (i < n && (s[i] == '+' || s[i] == '-'))
        i++;
    digits = skip_digits(s, n, &i);
    if (i < n && s[i] == '.') {
        i++;
        digits += skip_digits(s, n, &i);
    }
    if (digits == 0)
        return 0;
    if (i < n && (s[i] == 'e' || s[i] == 'E')) {
        i++;
        if (i < n && (s[i] == '+' || s[i] == '-'))
            i++;
        if (skip_digits(s, n, &i) == 0)
            return 0;
    }
    return i == n;
}

/* a scratch copy of a number for strtod: NUL-terminated, '.' as the locale's decimal point
   (a host may have called setlocale; the file's '.' must read the same in every locale) */
typedef struct {
    char *buf;
    size_t capacity;
    const char *point;
    size_t point_n;
} scratch;

static int to_double(scratch *s, span field, double *value)
{
    size_t need = field.n * s->point_n + 1, i, k = 0;
    if (need > s->capacity) {
        char *grown = realloc(s->buf, need);
        if (grown == NULL)
            return -1;
        s->buf = grown;
        s->capacity = need;
    }
    for (i = 0; i < field.n; i++) {
        if (field.p[i] == '.') {
            memcpy(s->buf + k, s->point, s->point_n);
            k += s->point_n;
        } else {
            s->buf[k++] = field.p[i];
        }
    }
    s->buf[k] = '\0';
    *value = strtod(s->buf, NULL); /* underflow to 0 or overflow to inf as float() */
    return 0;
}

static int bad_value(const reader *r, size_t line, const char *col, span field, int cut_shown)
{
    ec_text text = ec_text_start(r->message, r->size);
    size_t shown = field.n < SHOWN_BYTES ? field.n : SHOWN_BYTES;
    span cut;
    char *cut_text;
    cut.p = field.p;
    cut.n = shown;
    ec_text_add(&text, r->path);
    ec_text_add(&text, ": line ");
    ec_text_size(&text, line);
    ec_text_add(&text, ", column ");
    ec_text_repr(&text, col, strlen(col));
    ec_text_add(&text, ": ");
    cut_text = field_text(cut);
    if (cut_text == NULL)
        return fail_text(r, "cannot read (out of memory)");
    ec_text_repr(&text, cut_text, strlen(cut_text));
    free(cut_text);
    if (cut_shown && field.n > SHOWN_BYTES)
        ec_text_add(&text, "...");
    ec_text_add(&text, " is not a finite number");
    return -1;
}

/* _row: the numbers of one data line into column-major values (row r of n_rows) */
static int read_row(const reader *r, scratch *s, size_t line_number, span line, char **cols,
                    size_t n_cols, double *values, size_t row, size_t n_rows)
{
    const char *at = line.p;
    size_t n_fields = count_fields(line), j;
    if (n_fields != n_cols) {
        ec_text text = ec_text_start(r->message, r->size);
        ec_text_add(&text, r->path);
        ec_text_add(&text, ": line ");
        ec_text_size(&text, line_number);
        ec_text_add(&text, ": ");
        ec_text_size(&text, n_fields);
        ec_text_add(&text, " fields, the header has ");
        ec_text_size(&text, n_cols);
        return -1;
    }
    for (j = 0; j < n_cols; j++) {
        span field = next_field(line, &at);
        double value = NAN;
        if (is_number(field) && to_double(s, field, &value) != 0)
            return fail_text(r, "cannot read (out of memory)");
        if (!isfinite(value))
            return bad_value(r, line_number, cols[j], field, 1);
        values[j * n_rows + row] = value;
    }
    return 0;
}

static void free_names(char **names, size_t n)
{
    size_t j;
    if (names == NULL)
        return;
    for (j = 0; j < n; j++)
        free(names[j]);
    free(names);
}

/* the header's fields as names[n_cols] */
static int header_names(const reader *r, span header, char ***names, size_t *n_cols)
{
    const char *at = header.p;
    size_t n = count_fields(header), j;
    char **cols = calloc(n, sizeof *cols);
    if (cols == NULL)
        return fail_text(r, "cannot read (out of memory)");
    for (j = 0; j < n; j++) {
        cols[j] = field_text(next_field(header, &at));
        if (cols[j] == NULL) {
            free_names(cols, j);
            return fail_text(r, "cannot read (out of memory)");
        }
    }
    *names = cols;
    *n_cols = n;
    return 0;
}

/* the data lines after the header: their number */
static size_t count_rows(const char *at, const char *end)
{
    size_t n = 0;
    while (at != NULL)
        n += !is_blank(next_line(&at, end));
    return n;
}

static int parse(const reader *r, const char *data, size_t n, const char *const *first,
                 const char *const *allowed, const char *const *required, ec_table *table)
{
    const char *at = data, *end = data + n;
    size_t line_number = 0, n_rows, row = 0;
    span header;
    scratch s;
    int status = 0;
    if (n >= 3 && memcmp(data, "\xef\xbb\xbf", 3) == 0)
        at += 3;
    do {
        if (at == NULL)
            return fail_text(r, "no header line");
        header = next_line(&at, end);
        line_number++;
    } while (is_blank(header));
    if (header_names(r, header, &table->names, &table->n_cols) != 0)
        return -1;
    if (check_columns(r, table->names, table->n_cols, first, allowed, required) != 0)
        return -1;
    n_rows = count_rows(at, end);
    if (n_rows > SIZE_MAX / sizeof(double) / table->n_cols)
        return fail_text(r, "cannot read (out of memory)");
    table->values = malloc(n_rows * table->n_cols * sizeof(double) + 1);
    if (table->values == NULL)
        return fail_text(r, "cannot read (out of memory)");
    table->n_rows = n_rows;
    s.buf = NULL;
    s.capacity = 0;
    s.point = localeconv()->decimal_point;
    if (s.point == NULL || s.point[0] == '\0')
        s.point = ".";
    s.point_n = strlen(s.point);
    while (status == 0 && at != NULL) {
        span line = next_line(&at, end);
        line_number++;
        if (is_blank(line))
            continue;
        status = read_row(r, &s, line_number, line, table->names, table->n_cols, table->values, row++, n_rows);
    }
    free(s.buf);
    return status;
}

int ec_table_read(const char *path, const char *const *first, const char *const *allowed,
                  const char *const *required, ec_table *table, char *message, size_t size)
{
    reader r;
    char *data;
    size_t n;
    int status;
    r.path = path;
    r.message = message;
    r.size = size;
    memset(table, 0, sizeof *table);
    if (size > 0)
        message[0] = '\0';
    if (read_bytes(&r, &data, &n) != 0)
        return -1;
    status = parse(&r, data, n, first, allowed, required, table);
    free(data);
    if (status != 0)
        ec_table_free(table);
    return status;
}

int ec_table_index(const ec_table *table, const char *name)
{
    size_t j;
    for (j = 0; j < table->n_cols; j++)
        if (strcmp(table->names[j], name) == 0)
            return (int)j;
    return -1;
}

const double *ec_table_column(const ec_table *table, const char *name)
{
    int j = ec_table_index(table, name);
    return j < 0 ? NULL : table->values + (size_t)j * table->n_rows;
}

void ec_table_free(ec_table *table)
{
    free_names(table->names, table->n_cols);
    free(table->values);
    memset(table, 0, sizeof *table);
}

size_t ec_search_right(const double *x, size_t n, double q)
{
    size_t lo = 0, hi = n; /* the answer is in [lo, hi] */
    while (lo < hi) {
        size_t mid = lo + (hi - lo) / 2;
        if (x[mid] <= q)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

double ec_interp(double q, const double *x, const double *y, size_t n)
{
    size_t right;
    double slope, out;
    if (isnan(q))
        return q;
    right = ec_search_right(x, n, q); /* x[right - 1] <= q < x[right] */
    if (right == 0)
        return y[0];
    if (right == n || x[right - 1] == q)
        return y[right - 1];
    slope = (y[right] - y[right - 1]) / (x[right] - x[right - 1]);
    out = slope * (q - x[right - 1]) + y[right - 1];
    if (isnan(out)) { /* as numpy: if we get nan in one direction, try the other */
        out = slope * (q - x[right]) + y[right];
        if (isnan(out) && y[right - 1] == y[right])
            out = y[right - 1];
    }
    return out;
}

int ec_check_table_file(const char *path, const char *parameter, char *message, size_t size)
{
    ec_stat_t info;
    ec_text text;
    if (ec_stat(path, &info) != 0)
        return 0; /* the reader reports a missing file with its own message */
    if ((double)info.st_size <= (double)EC_MAX_TABLE_BYTES)
        return 0;
    text = ec_text_start(message, size);
    ec_text_add(&text, parameter);
    ec_text_add(&text, "=");
    ec_text_repr(&text, path, strlen(path));
    ec_text_add(&text, " is ");
    ec_text_size(&text, (size_t)info.st_size);
    ec_text_add(&text, " bytes; tables of at most ");
    ec_text_size(&text, (size_t)EC_MAX_TABLE_BYTES);
    ec_text_add(&text, " bytes are read");
    return -1;
}
