/* meta.c - META chunk: the metadata map (spec section 4).
 *
 * Takes the CRC-checked META payload; gives N, M, B, F, the frame times and the optional
 * `unit`, `unit_m` and `producer` values, after enforcing the types and ranges of section 4.
 *
 * Two passes. (1) A bounds-checked walk of the msgpack bytes (check_structure), iterative,
 * that enforces "a string, binary or array longer than the payload ... is CORRUPT", the
 * nesting depth, exactly one object filling the payload, valid UTF-8 in every str, "Map keys at
 * every depth MUST be strings, integers or nil" and well-formed timestamp extensions (type -1).
 * Only then (2) does msgpack-c build the object tree: its allocations are proportional to the
 * counts it reads (24 or 48 bytes per array or map entry), which pass 1 has bounded by the
 * payload length. The tree is checked against KEYS, one row per key of the spec's table in its
 * order (type, range, required), by one generic checker, then against the rules after the table.
 */
#include "internal.h"

#include <math.h>
#include <msgpack.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

/* ---- pass 1: structure --------------------------------------------------------------- */

int ssk__utf8_valid(const uint8_t *s, size_t n) {
    size_t i = 0;
    while (i < n) {
        uint8_t c = s[i];
        if (c < 0x80) { i++; continue; }
        size_t len;
        uint32_t cp;
        if (c >= 0xC2 && c <= 0xDF) { len = 2; cp = c & 0x1F; }
        else if (c >= 0xE0 && c <= 0xEF) { len = 3; cp = c & 0x0F; }
        else if (c >= 0xF0 && c <= 0xF4) { len = 4; cp = c & 0x07; }
        else return 0;
        if (n - i < len) return 0;
        for (size_t k = 1; k < len; k++) {
            if ((s[i + k] & 0xC0) != 0x80) return 0;
            cp = (cp << 6) | (s[i + k] & 0x3F);
        }
        if ((len == 3 && cp < 0x800) || (len == 4 && (cp < 0x10000 || cp > 0x10FFFF))) return 0;
        if (cp >= 0xD800 && cp <= 0xDFFF) return 0;
        i += len;
    }
    return 1;
}

static uint64_t be(const uint8_t *p, int bytes) {
    uint64_t v = 0;
    for (int i = 0; i < bytes; i++) v = (v << 8) | p[i];
    return v;
}

/* The kind of msgpack object a type byte starts that is not a valid map key. */
static const char *kind_name(uint8_t c) {
    if (c == 0xc2 || c == 0xc3) return "a boolean";
    if (c == 0xca || c == 0xcb) return "a float";
    if (c >= 0xc4 && c <= 0xc6) return "a binary";
    if ((c >= 0xc7 && c <= 0xc9) || (c >= 0xd4 && c <= 0xd8)) return "an extension";
    if ((c >= 0x90 && c <= 0x9f) || c == 0xdc || c == 0xdd) return "an array";
    return "a map";
}

/* Walks one msgpack object filling p[0..n); see the file comment. */
static int check_structure(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset) {
    struct { uint64_t left; int map; uint64_t index; } stack[SSK_HARD_DEPTH + 2];
    int top = 0;               /* number of open containers */
    size_t at = 0;
    int done = 0;
    uint32_t limit = a->limits.max_depth;
#define BAD(...) return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)(offset + at), __VA_ARGS__)
    while (!done) {
        if (at >= n) BAD("META: the msgpack object ends before its end (payload of %zu bytes)", n);
        uint32_t depth = (uint32_t)top + 1;
        if (depth > SSK_HARD_DEPTH) BAD("META: nesting deeper than %u", SSK_HARD_DEPTH);
        if (depth > limit)
            return ssk__fail(a, SSK_ERR_LIMIT, (int64_t)(offset + at), "META: nesting deeper than the limit %u", limit);
        int is_key = top > 0 && stack[top - 1].map && (stack[top - 1].index % 2 == 0);
        uint8_t c = p[at];
        size_t left = n - at - 1;
        uint64_t len = 0;      /* payload bytes after the header (str, bin, ext) */
        size_t head = 1;       /* header bytes */
        uint64_t count = 0;    /* entries of a container */
        int container = 0, map = 0, str = 0, ext = 0;
        if (c <= 0x7f || c >= 0xe0 || c == 0xc0 || c == 0xc2 || c == 0xc3) {
        } else if (c <= 0x8f) { container = map = 1; count = c & 0x0f; }
        else if (c <= 0x9f) { container = 1; count = c & 0x0f; }
        else if (c <= 0xbf) { str = 1; len = c & 0x1f; }
        else if (c == 0xc1) BAD("META: byte 0xc1 is not msgpack");
        else if (c >= 0xc4 && c <= 0xc6) { head = 1 + (1u << (c - 0xc4)); }
        else if (c >= 0xc7 && c <= 0xc9) { head = 2 + (1u << (c - 0xc7)); ext = 1; }
        else if (c == 0xca) head = 5;
        else if (c == 0xcb) head = 9;
        else if (c >= 0xcc && c <= 0xcf) head = 1 + (1u << (c - 0xcc));
        else if (c >= 0xd0 && c <= 0xd3) head = 1 + (1u << (c - 0xd0));
        else if (c >= 0xd4 && c <= 0xd8) { head = 2; len = 1u << (c - 0xd4); ext = 1; }
        else if (c >= 0xd9 && c <= 0xdb) { head = 1 + (1u << (c - 0xd9)); str = 1; }
        else if (c == 0xdc || c == 0xdd) { head = c == 0xdc ? 3 : 5; container = 1; }
        else { head = c == 0xde ? 3 : 5; container = map = 1; } /* 0xde, 0xdf */
        if (head - 1 > left) BAD("META: a msgpack header runs past the payload");
        if ((c >= 0xc4 && c <= 0xc6) || (c >= 0xd9 && c <= 0xdb)) len = be(p + at + 1, (int)head - 1);
        if (c >= 0xc7 && c <= 0xc9) len = be(p + at + 1, (int)head - 2);
        if (c >= 0xdc && c <= 0xdf) count = be(p + at + 1, (int)head - 1);
        left -= head - 1;
        if (len > left) BAD("META: a string, binary or extension of %llu bytes is longer than the payload",
                            (unsigned long long)len);
        if (str && !ssk__utf8_valid(p + at + head, (size_t)len)) BAD("META: a string is not valid UTF-8");
        if (ext && (int8_t)p[at + head - 1] == -1) {          /* timestamp: 4, 8 or 12 bytes */
            const uint8_t *d = p + at + head;
            if (len != 4 && len != 8 && len != 12) BAD("META: a timestamp extension of %llu bytes",
                                                       (unsigned long long)len);
            uint64_t ns = len == 8 ? be(d, 8) >> 34 : len == 12 ? be(d, 4) : 0;
            if (ns > 999999999u) BAD("META: a timestamp with %llu nanoseconds", (unsigned long long)ns);
        }
        /* "Map keys at every depth MUST be strings, integers or nil (not arrays or maps)" */
        if (is_key && !(str || c == 0xc0 || c <= 0x7f || c >= 0xe0 || (c >= 0xcc && c <= 0xd3)))
            BAD("META: a map key is %s, expected a string, an integer or nil", kind_name(c));
        at += head + (size_t)len;
        if (top > 0) stack[top - 1].index++;
        if (container) {
            uint64_t items = map ? 2 * count : count;
            if (items > n - at) BAD("META: a container of %llu entries is longer than the payload",
                                    (unsigned long long)count);
            if (items > 0) {
                stack[top].left = items;
                stack[top].map = map;
                stack[top].index = 0;
                top++;
                continue;
            }
        }
        /* one object completed: pop finished containers */
        while (top > 0 && --stack[top - 1].left == 0) top--;
        if (top == 0) done = 1;
        if (top > 0) continue;
    }
    if (at != n) BAD("META: %zu bytes follow the msgpack map", n - at);
#undef BAD
    return SSK_OK;
}

/* ---- pass 2: types ------------------------------------------------------------------- */

static int is_int(const msgpack_object *o) {
    return o->type == MSGPACK_OBJECT_POSITIVE_INTEGER || o->type == MSGPACK_OBJECT_NEGATIVE_INTEGER;
}

/* "float" means a msgpack float or integer whose value is finite. */
static int is_float(const msgpack_object *o) {
    if (is_int(o)) return 1;
    return (o->type == MSGPACK_OBJECT_FLOAT32 || o->type == MSGPACK_OBJECT_FLOAT64) && isfinite(o->via.f64);
}

static double as_double(const msgpack_object *o) {
    if (o->type == MSGPACK_OBJECT_POSITIVE_INTEGER) return (double)o->via.u64;
    if (o->type == MSGPACK_OBJECT_NEGATIVE_INTEGER) return (double)o->via.i64;
    return o->via.f64;
}

/* Exact comparison of two numbers (ints of any msgpack range, finite doubles): -1, 0, 1. */
static int cmp_int_double(int neg, uint64_t mag, double d) {
    /* the integer is -mag when neg, else mag */
    if (d >= 18446744073709551616.0) return -1;
    if (d < -9223372036854775808.0) return 1;
    double fl = floor(d);
    int fneg = fl < 0;
    uint64_t fmag = fneg ? (uint64_t)(-(fl + 1)) + 1 : (uint64_t)fl;   /* |fl| exactly */
    int c;
    if (neg != fneg) c = neg ? -1 : 1;
    else if (mag == fmag) c = 0;
    else c = ((mag < fmag) != neg) ? -1 : 1;
    if (c == 0 && d > fl) c = -1;
    return c;
}

static int num_cmp(const msgpack_object *x, const msgpack_object *y) {
    int xi = is_int(x), yi = is_int(y);
    if (!xi && !yi) return x->via.f64 < y->via.f64 ? -1 : x->via.f64 > y->via.f64;
    if (xi && yi) {
        int xn = x->type == MSGPACK_OBJECT_NEGATIVE_INTEGER, yn = y->type == MSGPACK_OBJECT_NEGATIVE_INTEGER;
        if (xn != yn) return xn ? -1 : 1;
        if (xn) return x->via.i64 < y->via.i64 ? -1 : x->via.i64 > y->via.i64;
        return x->via.u64 < y->via.u64 ? -1 : x->via.u64 > y->via.u64;
    }
    if (xi) {
        int neg = x->type == MSGPACK_OBJECT_NEGATIVE_INTEGER;
        uint64_t mag = neg ? (uint64_t)(-(x->via.i64 + 1)) + 1 : x->via.u64;
        return cmp_int_double(neg, mag, y->via.f64);
    }
    return -num_cmp(y, x);
}

/* The value of the last occurrence of `key` (Python's dict keeps the last), or NULL. */
static const msgpack_object *lookup(const msgpack_object *map, const char *key) {
    size_t kl = strlen(key);
    const msgpack_object *found = NULL;
    for (uint32_t i = 0; i < map->via.map.size; i++) {
        const msgpack_object *k = &map->via.map.ptr[i].key;
        if (k->type == MSGPACK_OBJECT_STR && k->via.str.size == kl && memcmp(k->via.str.ptr, key, kl) == 0)
            found = &map->via.map.ptr[i].val;
    }
    return found;
}

static char *dup_str(const msgpack_object *o) {
    size_t n = o->via.str.size;
    const char *nul = memchr(o->via.str.ptr, 0, n);
    if (nul) n = (size_t)(nul - o->via.str.ptr);
    char *s = (char *)malloc(n + 1);
    if (s) {
        memcpy(s, o->via.str.ptr, n);
        s[n] = 0;
    }
    return s;
}

/* ---- the key table of spec section 4, in its order ----------------------------------- */

typedef enum { V_COUNT, V_FLOAT, V_STR, V_MAP, V_ARRAY } value_type;   /* column "type" */
typedef enum { E_FLOAT, E_INT, E_STR } element_type;                     /* of an array */
typedef enum { L_THREE, L_FRAMES, L_VERTICES, L_BONES, L_EVEN } array_length;

typedef struct meta_key {
    const char *name;
    value_type type;
    int required;               /* column "required": MUST (the others are MAY or one of two) */
    const char *expected;       /* what the message says was expected */
    /* V_COUNT: ">= 1", the hard limit of section 12, the ssk_limits field, the archive field */
    uint32_t hard;
    size_t limit, count;
    int positive;               /* V_FLOAT: > 0 */
    element_type element;       /* V_ARRAY */
    array_length length;        /* V_ARRAY */
    /* the row's own constraint beyond its type, or NULL: SSK_OK or an error code */
    int (*rule)(ssk_archive *a, const msgpack_object *v, uint64_t offset);
} meta_key;

static int increasing(ssk_archive *a, const msgpack_object *v, uint64_t offset);
static int runs_cover(ssk_archive *a, const msgpack_object *v, uint64_t offset);

#define COUNT(key, hard_limit, field, member)                                                          \
    {key, V_COUNT, 1, "an integer >= 1", hard_limit, offsetof(ssk_limits, field), offsetof(ssk_archive, member), \
     0, E_INT, L_EVEN, NULL}
#define FLOAT(key, positive, expected) {key, V_FLOAT, 0, expected, 0, 0, 0, positive, E_FLOAT, L_EVEN, NULL}
#define OF_TYPE(key, type, expected) {key, type, 0, expected, 0, 0, 0, 0, E_FLOAT, L_EVEN, NULL}
#define ARRAY(key, element, length, expected, rule) {key, V_ARRAY, 0, expected, 0, 0, 0, 0, element, length, rule}

enum { K_VERTEX_COUNT, K_FACE_COUNT, K_BONE_COUNT, K_FRAME_COUNT, K_DT, K_T0, K_TIMES, K_UNIT, K_UNIT_M, K_GRAVITY,
       K_UP, K_PRODUCER, K_ENCODER, K_STRETCH, K_SOURCE_IDS, K_SOURCE_ID_RUNS, K_BONE_NAMES, K_COUNT };

static const meta_key KEYS[K_COUNT] = {
    COUNT("vertex_count", SSK_HARD_VERTICES, max_vertices, n),        /* N, 1 <= N <= 2^24 */
    COUNT("face_count", SSK_HARD_FACES, max_faces, m),                /* M, 1 <= M <= 2^25 */
    COUNT("bone_count", SSK_HARD_BONES, max_bones, b),                /* B, 1 <= B <= 4096 */
    COUNT("frame_count", SSK_HARD_FRAMES, max_frames, f),             /* F, 1 <= F <= 2^28 */
    FLOAT("dt", 1, "a finite number > 0"),
    FLOAT("t0", 0, "a finite number"),
    ARRAY("times", E_FLOAT, L_FRAMES, "an array of frame_count finite numbers, strictly increasing", increasing),
    OF_TYPE("unit", V_STR, "a string"),
    FLOAT("unit_m", 1, "a finite number > 0"),
    ARRAY("gravity", E_FLOAT, L_THREE, "an array of 3 finite numbers", NULL),
    ARRAY("up", E_FLOAT, L_THREE, "an array of 3 finite numbers", NULL),
    OF_TYPE("producer", V_STR, "a string"),
    OF_TYPE("encoder", V_MAP, "a map"),
    OF_TYPE("stretch", V_MAP, "a map"),
    ARRAY("source_ids", E_INT, L_VERTICES, "an array of vertex_count integers", NULL),
    ARRAY("source_id_runs", E_INT, L_EVEN, "[start, count, ...] pairs with counts >= 1 summing to vertex_count",
          runs_cover),
    ARRAY("bone_names", E_STR, L_BONES, "an array of bone_count strings", NULL),
};

/* The number of elements a V_ARRAY row asks for (L_EVEN: any even number). */
static int length_ok(const ssk_archive *a, array_length length, uint32_t size) {
    switch (length) {
    case L_THREE: return size == 3;
    case L_FRAMES: return size == a->f;
    case L_VERTICES: return size == a->n;
    case L_BONES: return size == a->b;
    default: return size % 2 == 0;
    }
}

static int element_ok(element_type element, const msgpack_object *o) {
    switch (element) {
    case E_FLOAT: return is_float(o);
    case E_INT: return is_int(o);
    default: return o->type == MSGPACK_OBJECT_STR;
    }
}

/* Whether v has the type (and range) of the row: "A known key with a value of the wrong type or
 * outside its range is CORRUPT". */
static int value_ok(const ssk_archive *a, const meta_key *key, const msgpack_object *v) {
    switch (key->type) {
    case V_COUNT: return v->type == MSGPACK_OBJECT_POSITIVE_INTEGER && v->via.u64 >= 1;
    case V_FLOAT: return is_float(v) && (!key->positive || as_double(v) > 0);
    case V_STR: return v->type == MSGPACK_OBJECT_STR;
    case V_MAP: return v->type == MSGPACK_OBJECT_MAP;
    default: break;
    }
    if (v->type != MSGPACK_OBJECT_ARRAY || !length_ok(a, key->length, v->via.array.size)) return 0;
    for (uint32_t i = 0; i < v->via.array.size; i++)
        if (!element_ok(key->element, &v->via.array.ptr[i])) return 0;
    return 1;
}

/* For the message: the count an array row's length is, as " (name = value)", or "". */
static void length_note(const ssk_archive *a, const meta_key *key, char *note, size_t size) {
    static const char *const names[] = {"frame_count", "vertex_count", "bone_count"};
    const uint32_t values[] = {a->f, a->n, a->b};
    note[0] = 0;
    if (key->type == V_ARRAY && key->length >= L_FRAMES && key->length <= L_BONES)
        snprintf(note, size, " (%s = %u)", names[key->length - L_FRAMES], values[key->length - L_FRAMES]);
}

static const char *type_name(const msgpack_object *o) {
    switch (o->type) {
    case MSGPACK_OBJECT_NIL: return "nil";
    case MSGPACK_OBJECT_BOOLEAN: return "a boolean";
    case MSGPACK_OBJECT_POSITIVE_INTEGER:
    case MSGPACK_OBJECT_NEGATIVE_INTEGER: return "an integer";
    case MSGPACK_OBJECT_FLOAT32:
    case MSGPACK_OBJECT_FLOAT64: return isfinite(o->via.f64) ? "a float" : "a non-finite float";
    case MSGPACK_OBJECT_STR: return "a string";
    case MSGPACK_OBJECT_ARRAY: return "an array";
    case MSGPACK_OBJECT_MAP: return "a map";
    default: return "a binary or an extension";
    }
}

/* For the message: a number as its value, anything else as its type. */
static void describe(const msgpack_object *o, char *out, size_t size) {
    if (o->type == MSGPACK_OBJECT_POSITIVE_INTEGER) snprintf(out, size, "%llu", (unsigned long long)o->via.u64);
    else if (o->type == MSGPACK_OBJECT_NEGATIVE_INTEGER) snprintf(out, size, "%lld", (long long)o->via.i64);
    else if (o->type == MSGPACK_OBJECT_FLOAT32 || o->type == MSGPACK_OBJECT_FLOAT64)
        snprintf(out, size, "%g", o->via.f64);
    else snprintf(out, size, "%s", type_name(o));
}

/* times: "strictly increasing", compared as the numbers they are */
static int increasing(ssk_archive *a, const msgpack_object *v, uint64_t offset) {
    const msgpack_object *t = v->via.array.ptr;
    for (uint32_t i = 1; i < v->via.array.size; i++)
        if (num_cmp(&t[i], &t[i - 1]) <= 0)
            return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset,
                             "META: key 'times' expected strictly increasing times (frame %u)", i);
    return SSK_OK;
}

/* source_id_runs: "every count >= 1, the counts sum to N" */
static int runs_cover(ssk_archive *a, const msgpack_object *v, uint64_t offset) {
    uint64_t sum = 0;
    int ok = 1;
    for (uint32_t j = 1; ok && j < v->via.array.size; j += 2) {
        const msgpack_object *x = &v->via.array.ptr[j];
        /* a count: >= 1; the running sum stays <= N (<= 2^24), so it cannot overflow */
        ok = x->type == MSGPACK_OBJECT_POSITIVE_INTEGER && x->via.u64 >= 1 && x->via.u64 <= a->n - sum;
        if (ok) sum += x->via.u64;
    }
    if (!ok || sum != a->n)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset,
                         "META: key 'source_id_runs' expected [start, count, ...] pairs with counts >= 1 summing to %u",
                         a->n);
    return SSK_OK;
}

/* CORRUPT for a value that fails its row: what was expected and what was found. */
static int bad_value(ssk_archive *a, const meta_key *key, const msgpack_object *v, uint64_t offset) {
    char note[48], got[64];
    length_note(a, key, note, sizeof note);
    describe(v, got, sizeof got);
    if (v->type == MSGPACK_OBJECT_ARRAY && key->type == V_ARRAY) {
        uint32_t i = 0, size = v->via.array.size;
        while (i < size && element_ok(key->element, &v->via.array.ptr[i])) i++;
        char element[32];
        if (i < size && length_ok(a, key->length, size)) {
            describe(&v->via.array.ptr[i], element, sizeof element);
            snprintf(got, sizeof got, "%s at element %u", element, i);
        } else {
            snprintf(got, sizeof got, "an array of %u entries", size);
        }
    }
    return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, "META: key '%s' expected %s%s, found %s", key->name,
                     key->expected, note, got);
}

/* Checks every row of KEYS against the map, in order; found[k] receives the value of row k (the
 * last occurrence of its key) or NULL. */
static int check_keys(ssk_archive *a, const msgpack_object *meta, uint64_t offset,
                      const msgpack_object *found[K_COUNT]) {
    for (int k = 0; k < K_COUNT; k++) {
        const meta_key *key = &KEYS[k];
        const msgpack_object *v = found[k] = lookup(meta, key->name);
        if (!v) {
            if (key->required)
                return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, "META: required key '%s' is missing", key->name);
            continue;
        }
        if (!value_ok(a, key, v)) return bad_value(a, key, v, offset);
        if (key->type == V_COUNT) {
            uint32_t lim = *(const uint32_t *)((const char *)&a->limits + key->limit);
            uint64_t max = key->hard < lim ? key->hard : lim;
            if (v->via.u64 > max)
                return ssk__fail(a, SSK_ERR_LIMIT, (int64_t)offset, "META: %s = %llu exceeds the limit %llu", key->name,
                                 (unsigned long long)v->via.u64, (unsigned long long)max);
            *(uint32_t *)((char *)a + key->count) = (uint32_t)v->via.u64;
        }
        int rc = key->rule ? key->rule(a, v, offset) : SSK_OK;
        if (rc) return rc;
    }
    return SSK_OK;
}

/* The rules after the table, which tie keys together. */
static int check_together(ssk_archive *a, const msgpack_object *found[K_COUNT], uint64_t offset) {
#define BAD(...) return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, __VA_ARGS__)
    /* "Having both dt and times, or neither, is CORRUPT" */
    if (!found[K_DT] == !found[K_TIMES]) BAD("META: expected exactly one of 'dt' and 'times'");
    /* t0: "MAY, only with dt" */
    if (found[K_T0] && !found[K_DT]) BAD("META: 't0' is only allowed with 'dt'");
    /* source_id_runs: "MAY, not with source_ids" */
    if (found[K_SOURCE_IDS] && found[K_SOURCE_ID_RUNS])
        BAD("META: 'source_ids' and 'source_id_runs' exclude each other");
    if (found[K_DT]) {
        double dt = as_double(found[K_DT]), t0 = found[K_T0] ? as_double(found[K_T0]) : 0.0;
        /* "With dt, t0 + dt (F - 1) (in float64) MUST be finite and
         * dt >= 2^-40 max(|t0|, |t0 + dt (F - 1)|), so that the frame times are distinct" */
        double end = t0 + dt * (double)(a->f - 1);
        double big = fabs(t0) > fabs(end) ? fabs(t0) : fabs(end);
        if (!isfinite(end) || dt < ldexp(big, SSK_DT_MIN_EXPONENT))
            BAD("META: dt = %g is too small against t0 = %g for %u distinct frame times", dt, t0, a->f);
    }
#undef BAD
    return SSK_OK;
}

/* Id number i (0..N-1) of the surface from source_ids (ids) or source_id_runs (runs, run r
 * covering ids j0 .. j0 + count - 1 from vertex j0's place), exactly, as a 128-bit value hi:lo. */
static void id_of(const msgpack_object *o, uint64_t plus, int64_t *hi, uint64_t *lo) {
    const int neg = o->type == MSGPACK_OBJECT_NEGATIVE_INTEGER;
    *lo = (neg ? (uint64_t)o->via.i64 : o->via.u64) + plus;
    *hi = (neg ? -1 : 0) + (*lo < plus);                     /* the carry of the addition */
}

/* The surface's ids (section 16.1, Ids of Kind 0): "META's source_ids or source_id_runs, or
 * 0 .. N-1 when META has neither", as their low 32 bits; those outside 0..2^32-1 exactly too. */
static int keep_ids(ssk_archive *a, const msgpack_object *ids, const msgpack_object *runs) {
    const uint32_t n = a->n;
    a->surface_ids = (uint32_t *)malloc((size_t)n * sizeof(uint32_t));
    if (!a->surface_ids) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the surface ids");
    const msgpack_object *run = runs ? runs->via.array.ptr : NULL;
    uint64_t in_run = 0;
    for (uint32_t i = 0; i < n; i++) {
        int64_t hi = 0;
        uint64_t lo = i;
        if (ids) {
            id_of(&ids->via.array.ptr[i], 0, &hi, &lo);
        } else if (run) {
            while (in_run == run[1].via.u64) run += 2, in_run = 0;    /* counts >= 1 summing to N */
            id_of(&run[0], in_run++, &hi, &lo);
        }
        a->surface_ids[i] = (uint32_t)lo;
        if (hi == 0 && lo <= 0xffffffffu) continue;
        if (!a->nwide++) a->wide_vertex = i;
    }
    return SSK_OK;
}

/* Keeps what the API gives: frame times, unit, producer, unit_m (N, M, B, F are set already). */
static int keep_values(ssk_archive *a, const msgpack_object *found[K_COUNT]) {
    if (found[K_DT]) {
        a->dt = as_double(found[K_DT]);
        a->t0 = found[K_T0] ? as_double(found[K_T0]) : 0.0;
    } else {
        /* F entries are present in the payload, so this allocation is bounded by its length */
        const msgpack_object *t = found[K_TIMES]->via.array.ptr;
        a->times = (double *)malloc((size_t)a->f * sizeof(double));
        if (!a->times) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the frame times");
        for (uint32_t i = 0; i < a->f; i++) a->times[i] = as_double(&t[i]);
        a->has_times = 1;
    }
    if (found[K_UNIT] && !(a->unit = dup_str(found[K_UNIT])))
        return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "out of memory");
    if (found[K_PRODUCER] && !(a->producer = dup_str(found[K_PRODUCER])))
        return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "out of memory");
    if (found[K_UNIT_M]) a->unit_m = as_double(found[K_UNIT_M]);
    return keep_ids(a, found[K_SOURCE_IDS], found[K_SOURCE_ID_RUNS]);
}

static int check_types(ssk_archive *a, const msgpack_object *meta, uint64_t offset) {
    /* "a map with string keys" */
    if (meta->type != MSGPACK_OBJECT_MAP)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, "META: expected a msgpack map, found %s",
                         type_name(meta));
    for (uint32_t i = 0; i < meta->via.map.size; i++)
        if (meta->via.map.ptr[i].key.type != MSGPACK_OBJECT_STR)
            return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset,
                             "META: expected string keys in the top-level map, found %s",
                             type_name(&meta->via.map.ptr[i].key));
    const msgpack_object *found[K_COUNT];
    int rc = check_keys(a, meta, offset, found);
    if (!rc) rc = check_together(a, found, offset);
    if (!rc) rc = keep_values(a, found);
    return rc;
}

int ssk__parse_meta(ssk_archive *a, const uint8_t *p, size_t n, uint64_t offset) {
    int rc = check_structure(a, p, n, offset);
    if (rc) return rc;
    msgpack_unpacked result;
    msgpack_unpacked_init(&result);
    size_t off = 0;
    msgpack_unpack_return ret = msgpack_unpack_next(&result, (const char *)p, n, &off);
    if (ret == MSGPACK_UNPACK_NOMEM_ERROR) {
        msgpack_unpacked_destroy(&result);
        return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "META: msgpack-c ran out of memory");
    }
    if (ret != MSGPACK_UNPACK_SUCCESS || off != n) {
        msgpack_unpacked_destroy(&result);
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, "META: expected one msgpack map, msgpack-c says %d",
                         (int)ret);
    }
    rc = check_types(a, &result.data, offset);
    msgpack_unpacked_destroy(&result);
    return rc;
}
