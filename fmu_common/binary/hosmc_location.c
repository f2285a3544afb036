/* The resource location (hosmc_location.h). */
#include <stdio.h>
#include <string.h>

#include "hosmc_location.h"

static int hex_value(char ch) {
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

static int same_letters(const char *a, const char *b, size_t n) { /* ASCII, case-insensitive */
    for (size_t i = 0; i < n; i++) {
        char x = a[i] >= 'A' && a[i] <= 'Z' ? (char)(a[i] + 32) : a[i];
        char y = b[i] >= 'A' && b[i] <= 'Z' ? (char)(b[i] + 32) : b[i];
        if (x != y || !x) return 0;
    }
    return 1;
}

int hosmc_resource_folder(const char *uri, const char *argument, char *out, size_t size, char *why,
                          size_t why_size) {
    if (!uri || !*uri) { snprintf(why, why_size, "no %s was given", argument); return 0; }
    const char *p = uri;
    if (same_letters(p, "file:", 5)) {
        p += 5;
        if (p[0] == '/' && p[1] == '/') { /* an authority: empty or localhost */
            p += 2;
            const char *end = strchr(p, '/');
            size_t authority = end ? (size_t)(end - p) : strlen(p);
            if (authority != 0 && !(authority == 9 && same_letters(p, "localhost", 9))) {
                snprintf(why, why_size, "the %s %s names the host '%.*s': only local files are supported",
                         argument, uri, (int)authority, p);
                return 0;
            }
            p += authority;
        }
    } else if (uri[0] != '/') {
        snprintf(why, why_size, "the %s %s is neither a file URI nor an absolute path", argument, uri);
        return 0;
    }
    if (*p != '/') { snprintf(why, why_size, "the %s %s has no absolute path", argument, uri); return 0; }
    size_t j = 0;
    int is_uri = p != uri;
    for (; *p && j + 1 < size; p++) {
        if (is_uri && *p == '%') {
            int hi = hex_value(p[1]), lo = hi < 0 ? -1 : hex_value(p[2]);
            if (lo < 0) { snprintf(why, why_size, "the %s %s has a malformed %%-escape", argument, uri); return 0; }
            char decoded = (char)(hi * 16 + lo);
            if (!decoded) { snprintf(why, why_size, "the %s %s encodes a NUL byte", argument, uri); return 0; }
            out[j++] = decoded;
            p += 2;
        } else if (is_uri && (*p == '?' || *p == '#')) {
            break; /* a query or fragment is not part of the path */
        } else {
            out[j++] = *p; /* a plain path is taken as it is */
        }
    }
    out[j] = '\0';
    while (j > 1 && out[j - 1] == '/') out[--j] = '\0';
    return 1;
}
