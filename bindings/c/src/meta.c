/* meta.c - META chunk: the metadata map (spec section 4).
 *
 * Takes the CRC-checked META payload; gives N, M, B, F, the frame times and the optional
 * `unit`, `unit_m` and `producer` values, after enforcing the types and ranges of section 4.
 *
 * Two passes. (1) A bounds-checked walk of the msgpack bytes (check_structure), iterative,
 * that enforces "a string, binary or array longer than the payload ... is CORRUPT", the
 * nesting depth, exactly one object filling the payload, and what the reference decoder
 * (Python msgpack, raw=False) also rejects: invalid UTF-8 in a str, map keys that are arrays or
 * maps (unhashable there), and malformed timestamp extensions (type -1). Only then (2) does
 * msgpack-c build the object tree: its allocations are proportional to the counts it reads
 * (24 or 48 bytes per array or map entry), which pass 1 has bounded by the payload length.
 */
#include "internal.h"

#include <math.h>
#include <msgpack.h>
#include <stdlib.h>
#include <string.h>

/* ---- pass 1: structure --------------------------------------------------------------- */

static int utf8_valid(const uint8_t *s, size_t n) {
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
        if (str && !utf8_valid(p + at + head, (size_t)len)) BAD("META: a string is not valid UTF-8");
        if (ext && (int8_t)p[at + head - 1] == -1) {          /* timestamp: 4, 8 or 12 bytes */
            const uint8_t *d = p + at + head;
            if (len != 4 && len != 8 && len != 12) BAD("META: a timestamp extension of %llu bytes",
                                                       (unsigned long long)len);
            uint64_t ns = len == 8 ? be(d, 8) >> 34 : len == 12 ? be(d, 4) : 0;
            if (ns > 999999999u) BAD("META: a timestamp with %llu nanoseconds", (unsigned long long)ns);
        }
        if (is_key && container) BAD("META: a map key is an array or a map");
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

static int check_types(ssk_archive *a, const msgpack_object *meta, uint64_t offset) {
#define BAD(...) return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)offset, __VA_ARGS__)
    if (meta->type != MSGPACK_OBJECT_MAP) BAD("META: expected a msgpack map, found msgpack type %d", meta->type);
    for (uint32_t i = 0; i < meta->via.map.size; i++)
        if (meta->via.map.ptr[i].key.type != MSGPACK_OBJECT_STR) BAD("META: expected string keys");
    static const char *names[4] = {"vertex_count", "face_count", "bone_count", "frame_count"};
    const uint64_t hard[4] = {SSK_HARD_VERTICES, SSK_HARD_FACES, SSK_HARD_BONES, SSK_HARD_FRAMES};
    const uint64_t lim[4] = {a->limits.max_vertices, a->limits.max_faces, a->limits.max_bones, a->limits.max_frames};
    uint32_t counts[4];
    for (int i = 0; i < 4; i++) {
        const msgpack_object *v = lookup(meta, names[i]);
        if (!v) BAD("META: required key '%s' is missing", names[i]);
        if (v->type != MSGPACK_OBJECT_POSITIVE_INTEGER || v->via.u64 < 1)
            BAD("META: key '%s' expected an integer >= 1", names[i]);
        uint64_t max = hard[i] < lim[i] ? hard[i] : lim[i];
        if (v->via.u64 > max)
            return ssk__fail(a, SSK_ERR_LIMIT, (int64_t)offset, "META: %s = %llu exceeds the limit %llu", names[i],
                             (unsigned long long)v->via.u64, (unsigned long long)max);
        counts[i] = (uint32_t)v->via.u64;
    }
    a->n = counts[0];
    a->m = counts[1];
    a->b = counts[2];
    a->f = counts[3];
    const msgpack_object *dt = lookup(meta, "dt"), *times = lookup(meta, "times"), *t0 = lookup(meta, "t0");
    if (!dt == !times) BAD("META: expected exactly one of 'dt' and 'times'");
    if (dt) {
        if (!is_float(dt) || !(as_double(dt) > 0)) BAD("META: key 'dt' expected a finite number > 0");
        if (t0 && !is_float(t0)) BAD("META: key 't0' expected a finite number");
        a->dt = as_double(dt);
        a->t0 = t0 ? as_double(t0) : 0.0;
        /* "With dt, t0 + dt (F - 1) (in float64) MUST be finite and
         * dt >= 2^-40 max(|t0|, |t0 + dt (F - 1)|), so that the frame times are distinct" */
        double end = a->t0 + a->dt * (double)(a->f - 1);
        double big = fabs(a->t0) > fabs(end) ? fabs(a->t0) : fabs(end);
        if (!isfinite(end) || a->dt < ldexp(big, -40))
            BAD("META: dt = %g is too small against t0 = %g for %u distinct frame times", a->dt, a->t0, a->f);
    } else {
        if (t0) BAD("META: 't0' is only allowed with 'dt'");
        if (times->type != MSGPACK_OBJECT_ARRAY || times->via.array.size != a->f)
            BAD("META: key 'times' expected an array of %u finite numbers", a->f);
        const msgpack_object *t = times->via.array.ptr;
        for (uint32_t i = 0; i < a->f; i++)
            if (!is_float(&t[i])) BAD("META: key 'times' expected an array of %u finite numbers", a->f);
        for (uint32_t i = 1; i < a->f; i++)
            if (num_cmp(&t[i], &t[i - 1]) <= 0) BAD("META: key 'times' expected strictly increasing times (frame %u)", i);
        /* F entries are present in the payload, so this allocation is bounded by its length */
        a->times = (double *)malloc((size_t)a->f * sizeof(double));
        if (!a->times) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the frame times");
        for (uint32_t i = 0; i < a->f; i++) a->times[i] = as_double(&t[i]);
        a->has_times = 1;
    }
    const msgpack_object *v;
    if ((v = lookup(meta, "unit")) && v->type != MSGPACK_OBJECT_STR) BAD("META: key 'unit' expected str");
    if (v && !(a->unit = dup_str(v))) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "out of memory");
    if ((v = lookup(meta, "producer")) && v->type != MSGPACK_OBJECT_STR) BAD("META: key 'producer' expected str");
    if (v && !(a->producer = dup_str(v))) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "out of memory");
    if ((v = lookup(meta, "encoder")) && v->type != MSGPACK_OBJECT_MAP) BAD("META: key 'encoder' expected a map");
    if ((v = lookup(meta, "stretch")) && v->type != MSGPACK_OBJECT_MAP) BAD("META: key 'stretch' expected a map");
    if ((v = lookup(meta, "unit_m"))) {
        if (!is_float(v) || !(as_double(v) > 0)) BAD("META: key 'unit_m' expected a finite number > 0");
        a->unit_m = as_double(v);
    }
    static const char *vec3[2] = {"gravity", "up"};
    for (int i = 0; i < 2; i++) {
        if (!(v = lookup(meta, vec3[i]))) continue;
        int ok = v->type == MSGPACK_OBJECT_ARRAY && v->via.array.size == 3;
        for (uint32_t j = 0; ok && j < 3; j++) ok = is_float(&v->via.array.ptr[j]);
        if (!ok) BAD("META: key '%s' expected an array of 3 finite numbers", vec3[i]);
    }
    if ((v = lookup(meta, "source_ids"))) {
        int ok = v->type == MSGPACK_OBJECT_ARRAY && v->via.array.size == a->n;
        for (uint32_t j = 0; ok && j < a->n; j++) ok = is_int(&v->via.array.ptr[j]);
        if (!ok) BAD("META: key 'source_ids' expected an array of %u integers", a->n);
    }
    /* source_id_runs: "array of 2R ints, MAY, not with source_ids ... every count >= 1, the
     * counts sum to N" */
    if ((v = lookup(meta, "source_id_runs"))) {
        if (lookup(meta, "source_ids")) BAD("META: 'source_ids' and 'source_id_runs' exclude each other");
        int ok = v->type == MSGPACK_OBJECT_ARRAY && v->via.array.size % 2 == 0;
        uint64_t sum = 0;
        for (uint32_t j = 0; ok && j < v->via.array.size; j++) {
            const msgpack_object *x = &v->via.array.ptr[j];
            ok = is_int(x);
            if (ok && j % 2 == 1) {
                /* a count: >= 1; the running sum stays <= N (<= 2^24), so it cannot overflow */
                ok = x->type == MSGPACK_OBJECT_POSITIVE_INTEGER && x->via.u64 >= 1 && x->via.u64 <= a->n - sum;
                if (ok) sum += x->via.u64;
            }
        }
        if (!ok || sum != a->n)
            BAD("META: key 'source_id_runs' expected [start, count, ...] pairs with counts >= 1 summing to %u", a->n);
    }
    if ((v = lookup(meta, "bone_names"))) {
        int ok = v->type == MSGPACK_OBJECT_ARRAY && v->via.array.size == a->b;
        for (uint32_t j = 0; ok && j < a->b; j++) ok = v->via.array.ptr[j].type == MSGPACK_OBJECT_STR;
        if (!ok) BAD("META: key 'bone_names' expected an array of %u strings", a->b);
    }
#undef BAD
    return SSK_OK;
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
