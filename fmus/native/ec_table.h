/*
 * Headed numeric CSV tables, read as components/tables.py reads them (read_table): the
 * same format (see its docstring), the same doubles (strtod, correctly rounded, as
 * float()), the same refusals with the same messages, naming the file and the line.
 * And fmus/_runtime.py's check_table_file (the size bound of a table parameter).
 */
#ifndef EC_TABLE_H
#define EC_TABLE_H

#include <stddef.h>

/* fmus._runtime.MAX_TABLE_BYTES: largest table file an FMU reads [bytes] */
#define EC_MAX_TABLE_BYTES (64L * 1024L * 1024L)

typedef struct {
    size_t n_rows;  /* data lines */
    size_t n_cols;  /* header fields, the first column included */
    char **names;   /* [n_cols] column names as Python has them (bytes outside ASCII as \xNN) */
    double *values; /* [n_cols * n_rows], column by column: column c is values + c * n_rows */
} ec_table;

/* read_table(path, first, allowed, required): the name lists end with NULL. Returns 0 and
   fills *table (free it with ec_table_free), or -1 with str(ValueError) in message[size] and
   *table empty. Never crashes on any file content: NUL bytes, huge lines, no final newline. */
int ec_table_read(const char *path, const char *const *first, const char *const *allowed,
                  const char *const *required, ec_table *table, char *message, size_t size);
/* the column called name, or NULL */
const double *ec_table_column(const ec_table *table, const char *name);
/* index of the column called name, or -1 */
int ec_table_index(const ec_table *table, const char *name);
void ec_table_free(ec_table *table);

/* lookups in table columns ----------------------------------------------------------- */

/* numpy.searchsorted(x[n], q, side="right") for an increasing x: how many x are <= q */
size_t ec_search_right(const double *x, size_t n, double q);
/* numpy.interp(q, x[n], y[n]) for a strictly increasing x, n >= 1 (numpy's arithmetic: the
   end values held outside, y[j] at a knot, slope * (q - x[j]) + y[j] between) */
double ec_interp(double q, const double *x, const double *y, size_t n);

/* check_table_file(path, parameter): 0, or -1 with str(StepError) in message[size] when the
   file is larger than EC_MAX_TABLE_BYTES (a file that cannot be examined passes: the reader
   reports it with its own message) */
int ec_check_table_file(const char *path, const char *parameter, char *message, size_t size);

#endif
