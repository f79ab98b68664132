/*
 * ec_table_probe <hex of a UTF-8 path>: read the table at that path with fmus/native/ec_table.c
 * (first column "t", other columns "v") and print, one per line, the columns' values as the 16
 * hex digits of their IEEE bits, or "error: <message>". The path comes hex-encoded so that a
 * Windows build (under wine) receives its UTF-8 bytes whatever the code page of the command line.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ec_table.h"

static int hex_value(char c)
{
    return c >= '0' && c <= '9' ? c - '0' : (c >= 'a' && c <= 'f' ? c - 'a' + 10 : -1);
}

int main(int argc, char **argv)
{
    static const char *const first[] = {"t", NULL};
    static const char *const allowed[] = {"v", NULL};
    char path[4096], message[2048];
    size_t n, i, j;
    ec_table table;
    if (argc != 2 || (n = strlen(argv[1])) % 2 != 0 || n / 2 >= sizeof path)
        return 2;
    for (i = 0; i < n / 2; i++) {
        int hi = hex_value(argv[1][2 * i]), lo = hex_value(argv[1][2 * i + 1]);
        if (hi < 0 || lo < 0)
            return 2;
        path[i] = (char)(hi * 16 + lo);
    }
    path[n / 2] = '\0';
    if (ec_table_read(path, first, allowed, NULL, &table, message, sizeof message) != 0) {
        printf("error: %s\n", message);
        return 0;
    }
    for (j = 0; j < table.n_cols; j++)
        for (i = 0; i < table.n_rows; i++) {
            uint64_t bits;
            memcpy(&bits, &table.values[j * table.n_rows + i], sizeof bits);
            printf("%08lx%08lx\n", (unsigned long)(bits >> 32), (unsigned long)(bits & 0xffffffffUL));
        }
    ec_table_free(&table);
    return 0;
}
