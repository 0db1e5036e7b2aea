/* json.h - a small JSON reader (RFC 8259) for the test programs: the conformance vectors'
 * sidecars (NAME.groups.json). Whole documents into a tree; numbers as double; strings as
 * NUL-terminated UTF-8 (\u escapes, surrogate pairs included). Not for untrusted input sizes:
 * the sidecars are the maintainers' files. */
#ifndef SSK_TESTS_JSON_H
#define SSK_TESTS_JSON_H
#include <stdlib.h>
#include <string.h>

enum { JSON_NULL, JSON_BOOL, JSON_NUMBER, JSON_STRING, JSON_ARRAY, JSON_OBJECT };

typedef struct json {
    int type;
    double number;           /* JSON_NUMBER, JSON_BOOL (0 or 1) */
    char *string;            /* JSON_STRING */
    size_t count;            /* JSON_ARRAY, JSON_OBJECT: items */
    struct json *items;      /* [count] */
    char **keys;             /* JSON_OBJECT: [count] */
} json;

static void json_free(json *v) {
    if (!v) return;
    free(v->string);
    for (size_t i = 0; i < v->count; i++) {
        json_free(&v->items[i]);
        if (v->keys) free(v->keys[i]);
    }
    free(v->items);
    free(v->keys);
    memset(v, 0, sizeof *v);
}

static void json_ws(const char **s) {
    while (**s == ' ' || **s == '\t' || **s == '\n' || **s == '\r') (*s)++;
}

static int json_hex4(const char *s, unsigned *out) {
    *out = 0;
    for (int i = 0; i < 4; i++) {
        char c = s[i];
        unsigned d = c >= '0' && c <= '9' ? (unsigned)(c - '0') : c >= 'a' && c <= 'f' ? (unsigned)(c - 'a' + 10)
                   : c >= 'A' && c <= 'F' ? (unsigned)(c - 'A' + 10) : 16u;
        if (d > 15) return 0;
        *out = *out * 16 + d;
    }
    return 1;
}

/* A string at *s (after its opening quote) into a malloc'ed UTF-8 copy; NULL when malformed. */
static char *json_string(const char **s) {
    const char *p = *s;
    char *out = (char *)malloc(strlen(p) + 1), *o = out;   /* escapes never grow the text */
    if (!out) return NULL;
    while (*p && *p != '"') {
        if (*p != '\\') {
            *o++ = *p++;
            continue;
        }
        p++;
        unsigned cp;
        switch (*p) {
        case '"': case '\\': case '/': *o++ = *p++; continue;
        case 'b': *o++ = '\b'; p++; continue;
        case 'f': *o++ = '\f'; p++; continue;
        case 'n': *o++ = '\n'; p++; continue;
        case 'r': *o++ = '\r'; p++; continue;
        case 't': *o++ = '\t'; p++; continue;
        case 'u':
            if (!json_hex4(p + 1, &cp)) goto bad;
            p += 5;
            if (cp >= 0xD800 && cp < 0xDC00) {       /* a surrogate pair */
                unsigned lo;
                if (p[0] != '\\' || p[1] != 'u' || !json_hex4(p + 2, &lo) || lo < 0xDC00 || lo > 0xDFFF) goto bad;
                cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
                p += 6;
            }
            if (cp < 0x80) {
                *o++ = (char)cp;
            } else if (cp < 0x800) {
                *o++ = (char)(0xC0 | cp >> 6);
                *o++ = (char)(0x80 | (cp & 0x3F));
            } else if (cp < 0x10000) {
                *o++ = (char)(0xE0 | cp >> 12);
                *o++ = (char)(0x80 | ((cp >> 6) & 0x3F));
                *o++ = (char)(0x80 | (cp & 0x3F));
            } else {
                *o++ = (char)(0xF0 | cp >> 18);
                *o++ = (char)(0x80 | ((cp >> 12) & 0x3F));
                *o++ = (char)(0x80 | ((cp >> 6) & 0x3F));
                *o++ = (char)(0x80 | (cp & 0x3F));
            }
            continue;
        default: goto bad;
        }
    }
    if (*p != '"') goto bad;
    *o = 0;
    *s = p + 1;
    return out;
bad:
    free(out);
    return NULL;
}

/* One value at *s into *v; returns 1 on success (*s after it). */
static int json_value(const char **s, json *v) {
    memset(v, 0, sizeof *v);
    json_ws(s);
    const char *p = *s;
    if (*p == '"') {
        (*s)++;
        v->type = JSON_STRING;
        return (v->string = json_string(s)) != NULL;
    }
    if (*p == '[' || *p == '{') {
        const int object = *p == '{';
        const char close = object ? '}' : ']';
        v->type = object ? JSON_OBJECT : JSON_ARRAY;
        (*s)++;
        json_ws(s);
        if (**s == close) {
            (*s)++;
            return 1;
        }
        size_t cap = 0;
        for (;;) {
            if (v->count == cap) {
                cap = cap ? 2 * cap : 8;
                json *items = (json *)realloc(v->items, cap * sizeof *items);
                char **keys = object ? (char **)realloc(v->keys, cap * sizeof *keys) : NULL;
                if (items) v->items = items;
                if (keys) v->keys = keys;
                if (!items || (object && !keys)) return 0;
            }
            if (object) {
                json_ws(s);
                if (**s != '"') return 0;
                (*s)++;
                char *key = json_string(s);
                if (!key) return 0;
                json_ws(s);
                if (**s != ':') {
                    free(key);
                    return 0;
                }
                (*s)++;
                v->keys[v->count] = key;
            }
            if (!json_value(s, &v->items[v->count])) {
                v->count++;
                return 0;
            }
            v->count++;
            json_ws(s);
            if (**s == ',') {
                (*s)++;
                continue;
            }
            if (**s != close) return 0;
            (*s)++;
            return 1;
        }
    }
    if (strncmp(p, "null", 4) == 0) return *s += 4, 1;
    if (strncmp(p, "true", 4) == 0) return v->type = JSON_BOOL, v->number = 1, *s += 4, 1;
    if (strncmp(p, "false", 5) == 0) return v->type = JSON_BOOL, *s += 5, 1;
    char *end;
    v->number = strtod(p, &end);
    if (end == p) return 0;
    v->type = JSON_NUMBER;
    *s = end;
    return 1;
}

/* The whole document text into *v; 1 on success. */
static int json_parse(const char *text, json *v) {
    const char *s = text;
    if (!json_value(&s, v)) {
        json_free(v);
        return 0;
    }
    json_ws(&s);
    if (*s) {
        json_free(v);
        return 0;
    }
    return 1;
}

/* The member `key` of object v, or NULL. */
static const json *json_get(const json *v, const char *key) {
    if (!v || v->type != JSON_OBJECT) return NULL;
    for (size_t i = 0; i < v->count; i++)
        if (strcmp(v->keys[i], key) == 0) return &v->items[i];
    return NULL;
}
#endif
