/*
 * Text rules every FMU binary of this project follows, the Python FMUs' wrapper
 * (fmus/wrapper/elevcosim_fmi2.c, elevcosim_fmi3.c) and the native core (ec_core.c,
 * ec_fmi2.c, ec_fmi3.c) alike, so both say the same in the same form:
 *  - a message handed to a host's logger is at most EC_LOG_MAX bytes with its terminator
 *    (FMI4cpp formats into a 1000-byte buffer), cut before a whole UTF-8 character and
 *    ending in "..." when cut; an FMI 2.0 logger's message is a format: every '%' doubled;
 *  - FMI 2.0 names in messages renamed for FMI 3.0 hosts (fmi2GetReal -> fmi3GetFloat64 ...);
 *  - the resource location: an RFC 3986 file: URI (percent-decoded, "%00" refused, only the
 *    local host), or a plain absolute path (FMI 3.0 passes one).
 * Definitions in a header (static): each binary compiles its own copy, nothing is exported.
 */
#ifndef EC_TEXT_H
#define EC_TEXT_H

#include <stdlib.h>
#include <string.h>

/* longest message handed to a host's logger, terminator included */
#define EC_LOG_MAX 1000

/* bytes of the UTF-8 sequence starting with `lead` (1 for a stray or invalid byte) */
static inline size_t ec_utf8_length(unsigned char lead) {
    if (lead >= 0xF0 && lead < 0xF8) return 4;
    if (lead >= 0xE0) return lead < 0xF0 ? 3 : 1;
    if (lead >= 0xC0) return 2;
    return 1;
}

/* offset of the first byte that is not valid UTF-8, or -1; *reason (if not NULL): Python's word for it */
static inline long ec_utf8_invalid_at(const char *text, const char **reason) {
    const unsigned char *s = (const unsigned char *)text;
    for (long i = 0; s[i];) {
        size_t n = ec_utf8_length(s[i]);
        if (n == 1 && s[i] >= 0x80) { if (reason) *reason = "invalid start byte"; return i; }
        for (size_t k = 1; k < n; ++k) {
            if (s[i + k] == 0) { if (reason) *reason = "unexpected end of data"; return i; }
            if ((s[i + k] & 0xC0) != 0x80) { if (reason) *reason = "invalid continuation byte"; return i; }
        }
        i += (long)n;
    }
    return -1;
}

/* `message` cut to EC_LOG_MAX bytes with its terminator (see above) into `out` (EC_LOG_MAX bytes);
   with double_percent every '%' is doubled (an FMI 2.0 logger's message is a format) */
static inline void ec_log_text(const char *message, int double_percent, char *out) {
    const size_t limit = EC_LOG_MAX - 1, cut = limit - 3;
    size_t n = strlen(message), o = 0, i = 0, fits = 0, fits_i = 0;
    while (i < n) {
        int percent = double_percent && message[i] == '%';
        size_t len = percent ? 1 : ec_utf8_length((unsigned char)message[i]);
        size_t add = percent ? 2 : len;
        if (i + len > n) len = add = n - i; /* a sequence cut short by the end */
        if (o + add <= cut) { fits = o + add; fits_i = i + len; }
        if (o + add > limit) { o = fits; i = fits_i; break; }
        o += add;
        i += len;
    }
    int truncated = i < n;
    size_t w = 0;
    for (size_t k = 0; w < o; ++k) {
        out[w++] = message[k];
        if (double_percent && message[k] == '%') out[w++] = '%';
    }
    if (truncated) { memcpy(out + w, "...", 3); w += 3; }
    out[w] = '\0';
}

/* `text` with its FMI 2.0 names renamed to FMI 3.0's (specific ones first), cut as ec_log_text */
static inline void ec_fmi3_text(const char *text, char *out) {
    static const char *const renames[][2] = {
        {"fmi2GetReal", "fmi3GetFloat64"}, {"fmi2SetReal", "fmi3SetFloat64"},
        {"fmi2GetInteger", "fmi3GetInt32"}, {"fmi2SetInteger", "fmi3SetInt32"},
        {"fmi2Instantiate", "fmi3InstantiateCoSimulation"},
        {"fmi2SetupExperiment", "fmi3EnterInitializationMode"},
        {"fmi2GetFMUstate", "fmi3GetFMUState"}, {"fmi2SetFMUstate", "fmi3SetFMUState"},
        {"fmi2FreeFMUstate", "fmi3FreeFMUState"}, {"fmi2SerializedFMUstateSize", "fmi3SerializedFMUStateSize"},
        {"fmi2SerializeFMUstate", "fmi3SerializeFMUState"}, {"fmi2DeSerializeFMUstate", "fmi3DeserializeFMUState"},
        {"fmuResourceLocation", "resourcePath"}, {"state StepComplete", "state StepMode"},
        {"state StepFailed", "state StepMode (after a discarded step)"},
        {"FMI 2.0", "FMI 3.0"}, {"fmi2", "fmi3"},
    };
    char wide[4 * EC_LOG_MAX];
    size_t o = 0, n_renames = sizeof renames / sizeof renames[0];
    for (const char *p = text; *p && o < sizeof wide - 1;) {
        size_t k = 0;
        while (k < n_renames && strncmp(p, renames[k][0], strlen(renames[k][0])) != 0) ++k;
        const char *put = k < n_renames ? renames[k][1] : p;
        size_t len = k < n_renames ? strlen(put) : 1;
        if (o + len >= sizeof wide) break;
        memcpy(wide + o, put, len);
        o += len;
        p += k < n_renames ? strlen(renames[k][0]) : 1;
    }
    wide[o] = '\0';
    ec_log_text(wide, 0, out);
}

static inline int ec_hex_value(char ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

static inline int ec_ascii_casecmp(const char *a, const char *b, size_t n) {
    for (size_t i = 0; i < n; ++i) {
        int x = a[i] >= 'A' && a[i] <= 'Z' ? a[i] + 32 : a[i], y = b[i] >= 'A' && b[i] <= 'Z' ? b[i] + 32 : b[i];
        if (x != y || x == 0) return x - y;
    }
    return 0;
}

static inline int ec_drive_path(const char *p) {
    return ((p[0] >= 'A' && p[0] <= 'Z') || (p[0] >= 'a' && p[0] <= 'z')) && p[1] == ':' &&
           (p[2] == '/' || p[2] == '\\');
}

/* The resource location as a local folder without a trailing separator (malloc'd); NULL with
 * *problem set when refused, NULL with no problem when the location is NULL or empty. Accepts
 * file:///p, file://localhost/p (the host in any case: RFC 3986 hosts are case-insensitive),
 * file:/p (percent-decoded; "%00" refused: a path cannot hold a NUL), file:///C:/p, and plain
 * absolute POSIX or Windows paths (taken as they are). */
static inline char *ec_resource_dir(const char *location, const char **problem) {
    *problem = NULL;
    if (location == NULL || *location == '\0') return NULL;
    const char *path = location;
    int encoded = 0;
    if (ec_ascii_casecmp(location, "file:", 5) == 0) {
        encoded = 1;
        path = location + 5;
        if (strncmp(path, "//", 2) == 0) {
            const char *authority = path + 2, *slash = strchr(authority, '/');
            if (slash == NULL) { *problem = "the resource URI has no path"; return NULL; }
            size_t len = (size_t)(slash - authority);
            if (len != 0 && !(len == 9 && ec_ascii_casecmp(authority, "localhost", 9) == 0)) {
                *problem = "the resource URI names a remote host (only local file: URIs are supported)";
                return NULL;
            }
            path = slash;
        }
        if (path[0] == '/' && ec_drive_path(path + 1)) ++path; /* file:///C:/... */
    }
    if (*path != '/' && !ec_drive_path(path) && strncmp(path, "\\\\", 2) != 0) {
        *problem = "the resource location is not an absolute file: URI or path";
        return NULL;
    }
    size_t n = strlen(path);
    char *dir = malloc(n + 1), *out = dir;
    if (dir == NULL) { *problem = "out of memory"; return NULL; }
    for (size_t i = 0; i < n; ++i) {
        if (encoded && path[i] == '%') {
            int hi = i + 2 < n ? ec_hex_value(path[i + 1]) : -1;
            int lo = hi >= 0 ? ec_hex_value(path[i + 2]) : -1;
            if (hi < 0 || lo < 0) { free(dir); *problem = "the resource URI has an invalid percent-encoding"; return NULL; }
            if (hi == 0 && lo == 0) {
                free(dir);
                *problem = "the resource URI has an encoded NUL (%00), which no file path can hold";
                return NULL;
            }
            *out++ = (char)(hi * 16 + lo);
            i += 2;
        } else if (encoded && (path[i] == '?' || path[i] == '#')) {
            break; /* query or fragment: not part of the path */
        } else {
            *out++ = path[i];
        }
    }
    *out = '\0';
    while (out > dir + 1 && (out[-1] == '/' || out[-1] == '\\')) *--out = '\0';
    return dir;
}

#endif
