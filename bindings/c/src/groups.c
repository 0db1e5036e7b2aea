/* groups.c - PGRP and PBLK chunks: particle groups (spec section 16; version 1.3).
 *
 * Takes the PGRP chunks the scan found (after RSDL, CRC-checked, the Kind of each read), the rig
 * and the surface's ids (meta.c); gives the decoder's list of groups: "the surface group first,
 * then the other PGRP chunks in file order", each with its ids, optional attribute and bound;
 * for Kinds 1 and 2 its rest positions and weights, for Kind 3 its positions. The payloads a PGRP
 * holds are read by the parsers of the chunks they copy: its Positions by residual.c's RBLK
 * reader (one frame, a prediction of 0), its Weights by skin.c's SKIN parser, both for G points
 * in group order. A moving group's frame loads its PBLK of the frame's block (residual.c again, G
 * points, the group's Max_Error, its own cache of one block), and frame f of such a group is "the prediction P of section 10 step 6
 * for the rest positions u_e (as float32) and the weights of the group, with the bone matrices
 * of frame f, computed in float64 ... plus Step q of the group's PBLK" (section 16.3).
 */
#include "internal.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static void group_free(ssk_group_data *g) {
    free(g->ids);
    free(g->attribute);
    free(g->positions);
    free(g->joints);
    free(g->w64);
    ssk__residual_free(g->res);
    free(g->pred64);
    memset(g, 0, sizeof *g);
}

void ssk__groups_free(ssk_archive *a) {
    if (!a->groups) return;
    free(a->groups[0].attribute);              /* the surface borrows the rest from the archive */
    for (uint32_t i = 1; i < a->ngroups; i++) group_free(&a->groups[i]);
    free(a->groups);
    a->groups = NULL;
    a->ngroups = 0;
}

/* One field of "four fields, each a u32 Size then Size bytes": its bytes and file offset. */
typedef struct pgrp_field {
    const uint8_t *p;
    uint32_t size;
    uint64_t offset;
} pgrp_field;

enum { F_IDS, F_ATTRIBUTE, F_POSITIONS, F_WEIGHTS, F_COUNT };
static const char *const FIELD_NAMES[F_COUNT] = {"Ids", "Attribute", "Positions", "Weights"};

/* The four fields from p[at..n): "each Size MUST be at most the bytes left in the payload" and
 * "The payload MUST end exactly at the end of the fourth field". */
static int pgrp_fields(ssk_archive *a, const uint8_t *p, size_t n, size_t at, uint64_t off, const char *what,
                       pgrp_field f[F_COUNT]) {
    for (int i = 0; i < F_COUNT; i++) {
        if (n - at < SSK_PGRP_FIELD_SIZE)
            return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)(off + at), "%s: the payload ends before the Size of %s",
                             what, FIELD_NAMES[i]);
        const uint32_t size = ssk__u32(p + at);
        at += SSK_PGRP_FIELD_SIZE;
        if (size > n - at)
            return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)(off + at - SSK_PGRP_FIELD_SIZE),
                             "%s: %s has Size %u, %zu bytes are left in the payload", what, FIELD_NAMES[i], size,
                             n - at);
        f[i] = (pgrp_field){p + at, size, off + at};
        at += size;
    }
    if (at != n)
        return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)(off + at), "%s: %zu bytes after the Weights field", what, n - at);
    return SSK_OK;
}

/* A zstd frame of G little-endian u32 (Ids) or f32 (Attribute) values into *out (malloc'ed, [G]),
 * converted in place to host order. */
static int values_field(ssk_archive *a, const pgrp_field *f, uint32_t count, const char *what, int f32, void **out) {
    uint8_t *data;
    *out = NULL;
    int rc = ssk__zstd_exact(a, f->p, f->size, (uint64_t)count * 4, f->offset, what, &data);
    if (rc) return rc;
    for (uint32_t i = 0; i < count; i++) {
        uint8_t *at = data + 4 * (size_t)i;
        const uint32_t u = ssk__u32(at);
        const float v = ssk__f32(at);
        if (f32) memcpy(at, &v, 4);
        else memcpy(at, &u, 4);
    }
    *out = data;
    return SSK_OK;
}

/* The fixed fields Kind .. Max_Error and Name, in the order of the table. */
static int pgrp_head(ssk_archive *a, const uint8_t *p, size_t n, uint64_t off, const char *what, ssk_group_data *g) {
    const int64_t o = (int64_t)off;
    if (n < SSK_PGRP_HEAD)
        return ssk__fail(a, SSK_ERR_CORRUPT, o, "%s: expected at least %u bytes, found %zu", what, SSK_PGRP_HEAD, n);
    /* "Kind | 0 surface, 1 interior, 2 carried, 3 static; other values RESERVED" */
    const unsigned kind = p[SSK_PGRP_KIND_AT], size = p[SSK_PGRP_NAME_SIZE_AT];
    if (kind >= SSK_KIND_COUNT)
        return ssk__fail(a, SSK_ERR_RESERVED, o + SSK_PGRP_KIND_AT, "%s: Kind %u is not assigned", what, kind);
    /* "Name_Size | S, 1 <= S <= 64" */
    if (size < 1 || size > SSK_PGRP_NAME_MAX)
        return ssk__fail(a, SSK_ERR_CORRUPT, o + SSK_PGRP_NAME_SIZE_AT, "%s: Name_Size must be 1..%u, found %u", what,
                         SSK_PGRP_NAME_MAX, size);
    /* "Reserved | MUST be 0 (RESERVED)" */
    for (unsigned i = 0; i < SSK_PGRP_RESERVED_SIZE; i++)
        if (p[SSK_PGRP_RESERVED_AT + i])
            return ssk__fail(a, SSK_ERR_RESERVED, o + SSK_PGRP_RESERVED_AT + i,
                             "%s: Reserved byte %u must be 0, found 0x%02x", what, i, p[SSK_PGRP_RESERVED_AT + i]);
    /* "Count | G, the group's particles: at least 1 (CORRUPT), at most 2^24 and the caller's limit
     * on N (LIMIT); Kind 0: MUST equal N" */
    const uint32_t count = ssk__u32(p + SSK_PGRP_COUNT_AT);
    const uint32_t most = a->limits.max_vertices < SSK_HARD_GROUP_COUNT ? a->limits.max_vertices : SSK_HARD_GROUP_COUNT;
    if (count == 0) return ssk__fail(a, SSK_ERR_CORRUPT, o + SSK_PGRP_COUNT_AT, "%s: Count is 0", what);
    if (count > most)
        return ssk__fail(a, SSK_ERR_LIMIT, o + SSK_PGRP_COUNT_AT, "%s: Count %u exceeds the limit %u", what, count, most);
    if (kind == SSK_KIND_SURFACE && count != a->n)
        return ssk__fail(a, SSK_ERR_CORRUPT, o + SSK_PGRP_COUNT_AT, "%s: Count %u of a Kind 0 group differs from N = %u",
                         what, count, a->n);
    /* "Max_Error | finite, > 0 and at most 2^48; Kind 0: MUST equal RSDL's Max_Error" */
    const double max_error = ssk__f64(p + SSK_PGRP_MAX_ERROR_AT);
    if (!(isfinite(max_error) && max_error > 0 && max_error <= SSK_COORD_BOUND))
        return ssk__fail(a, SSK_ERR_CORRUPT, o + SSK_PGRP_MAX_ERROR_AT,
                         "%s: Max_Error must be finite, > 0 and at most 2^48, found %g", what, max_error);
    if (kind == SSK_KIND_SURFACE && max_error != a->max_error)
        return ssk__fail(a, SSK_ERR_CORRUPT, o + SSK_PGRP_MAX_ERROR_AT,
                         "%s: Max_Error %.17g of a Kind 0 group differs from RSDL's %.17g", what, max_error, a->max_error);
    /* "Name | UTF-8, no byte below 0x20; names of the file's groups are distinct" (that last across
     * the chunks: pgrp_rules) */
    if (n - SSK_PGRP_HEAD < size)
        return ssk__fail(a, SSK_ERR_CORRUPT, o + SSK_PGRP_NAME_AT, "%s: the payload ends inside its Name of %u bytes",
                         what, size);
    const uint8_t *name = p + SSK_PGRP_NAME_AT;
    for (unsigned i = 0; i < size; i++)
        if (name[i] < SSK_PGRP_NAME_MIN_BYTE)
            return ssk__fail(a, SSK_ERR_CORRUPT, o + SSK_PGRP_NAME_AT + i, "%s: Name has byte 0x%02x, below 0x20", what,
                             name[i]);
    if (!ssk__utf8_valid(name, size))
        return ssk__fail(a, SSK_ERR_CORRUPT, o + SSK_PGRP_NAME_AT, "%s: Name is not valid UTF-8", what);
    memcpy(g->name, name, size);
    g->name[size] = 0;
    g->kind = kind;
    g->count = count;
    g->max_error = max_error;
    return SSK_OK;
}

/* PGRP number `index` (payload p[0..n) at file offset off) into g: its fixed fields and Name,
 * the framing of the four fields, which of them its Kind leaves empty, then their contents in
 * the order of the table (the reference decoder's order). */
static int parse_pgrp(ssk_archive *a, uint32_t index, const uint8_t *p, size_t n, uint64_t off, ssk_group_data *g) {
    char what[32], name[64];
    snprintf(what, sizeof what, "PGRP %u", index);
    int rc = pgrp_head(a, p, n, off, what, g);
    pgrp_field f[F_COUNT] = {{NULL, 0, 0}};
    if (!rc) rc = pgrp_fields(a, p, n, SSK_PGRP_NAME_AT + p[SSK_PGRP_NAME_SIZE_AT], off, what, f);
    if (rc) return rc;
    const unsigned kind = g->kind;
    const uint32_t count = g->count;
    /* "Ids: Kind 0: Size MUST be 0"; "Positions: Kind 0: Size MUST be 0"; "Weights: ... Kinds 0 and
     * 3: Size MUST be 0" */
    const int empty[F_COUNT] = {kind == SSK_KIND_SURFACE, 0, kind == SSK_KIND_SURFACE, !ssk__kind_moves(kind)};
    for (int i = 0; i < F_COUNT; i++)
        if (empty[i] && f[i].size)
            return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)(f[i].offset - SSK_PGRP_FIELD_SIZE),
                             "%s: %s must be empty for Kind %u, it has %u bytes", what, FIELD_NAMES[i], kind, f[i].size);
    /* 1. Ids: "a zstd frame that decompresses to exactly 4 G bytes: G u32 differences d[e], from
     * which the particle ids in group order are id[0] = d[0] and id[e] = (id[e-1] + d[e]) mod 2^32" */
    void *values = NULL;
    if (kind != SSK_KIND_SURFACE) {
        snprintf(name, sizeof name, "%s Ids", what);
        rc = values_field(a, &f[F_IDS], count, name, 0, &values);
        g->ids = (uint32_t *)values;
        if (rc) return rc;
        for (uint32_t e = 1; e < count; e++) g->ids[e] += g->ids[e - 1];      /* unsigned: modulo 2^32 */
    }
    /* 2. Attribute: "Size 0 (no attribute), or a zstd frame that decompresses to exactly 4 G bytes:
     * one f32 per particle in group order (vertex order for Kind 0), each finite" */
    if (f[F_ATTRIBUTE].size) {
        snprintf(name, sizeof name, "%s Attribute", what);
        rc = values_field(a, &f[F_ATTRIBUTE], count, name, 1, &values);
        g->attribute = (float *)values;
        if (rc) return rc;
        for (uint32_t i = 0; i < count; i++)
            if (!isfinite(g->attribute[i]))
                return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)f[F_ATTRIBUTE].offset, "%s: value %u is not finite",
                                 name, i);
    }
    /* 3. Positions: "an RBLK payload (section 15.2) with First_Frame 0, Block_Frames 1 and G points"
     * (residual.c) */
    if (kind != SSK_KIND_SURFACE) {
        snprintf(name, sizeof name, "%s Positions", what);
        const pgrp_field *pf = &f[F_POSITIONS];
        if (!(g->positions = (float *)malloc((size_t)count * 3 * sizeof(float))))
            return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "%s: out of memory", name);
        rc = ssk__residual_positions(a, pf->p, pf->size, pf->offset, count, g->max_error, name, g->positions);
        if (rc) return rc;
    }
    /* 4. Weights: "Kinds 1 and 2: a SKIN payload (section 7) for G points and B bones, its planes in
     * group order" (skin.c) */
    if (ssk__kind_moves(kind)) {
        snprintf(name, sizeof name, "%s Weights", what);
        const pgrp_field *wf = &f[F_WEIGHTS];
        uint32_t wmax;
        uint16_t *wq = NULL;
        rc = ssk__parse_weights(a, wf->p, wf->size, wf->offset, count, NULL, name, &g->k, &wmax, &g->joints, &wq);
        const size_t nk = (size_t)count * g->k;
        if (!rc && !(g->w64 = (double *)malloc((nk ? nk : 1) * sizeof(double))))
            rc = ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "%s: out of memory", name);
        for (size_t i = 0; !rc && i < nk; i++) g->w64[i] = wq[i] / (double)wmax;   /* W_k / W_max */
        free(wq);
    }
    return rc;
}

/* The rules across chunks for PGRP `index` once its fields are read: "at most one PGRP has Kind 0,
 * and it is the first PGRP chunk"; names distinct, and "Without a Kind 0 PGRP the surface group is
 * named surface (and no other group may have that name)". */
static int pgrp_rules(ssk_archive *a, uint32_t index, const ssk_group_data *g, uint64_t off) {
    if (g->kind == SSK_KIND_SURFACE) {
        if (index != 0)
            return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)off,
                             "PGRP %u: Kind 0 (the surface) is allowed only in the first PGRP", index);
        return SSK_OK;
    }
    for (uint32_t i = 0; i < a->ngroups; i++)          /* the surface's: its Kind 0 PGRP's, or "surface" */
        if (strcmp(a->groups[i].name, g->name) == 0)
            return ssk__fail(a, SSK_ERR_CORRUPT, (int64_t)off + SSK_PGRP_NAME_AT, "PGRP %u: a second group named '%s'",
                             index, g->name);
    return SSK_OK;
}

static int cmp_u32(const void *x, const void *y) {
    const uint32_t u = *(const uint32_t *)x, v = *(const uint32_t *)y;
    return u < v ? -1 : u > v;
}

/* After the last PGRP chunk: "every surface id (META's, which may be any msgpack integer) MUST be
 * in 0 .. 2^32 - 1", then "the ids of all groups, the surface's included (whether or not a Kind 0
 * PGRP names it), MUST be distinct" (CORRUPT). */
static int distinct_ids(ssk_archive *a) {
    const int64_t off = (int64_t)a->pgrp[a->npgrp - 1].offset + SSK_CHUNK_HEAD;    /* the last PGRP's payload */
    if (a->nwide)
        return ssk__fail(a, SSK_ERR_CORRUPT, off, "META: the surface's source id of vertex %u is not in 0 .. 2^32 - 1, "
                         "as a file with particle groups needs", a->wide_vertex);
    uint64_t total = a->n;
    for (uint32_t i = 1; i < a->ngroups; i++) total += a->groups[i].count;   /* <= 256 * 2^24 */
    uint32_t *all = total <= SIZE_MAX / sizeof(uint32_t) ? (uint32_t *)malloc((size_t)(total ? total : 1) * 4) : NULL;
    if (!all) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the ids of the groups");
    memcpy(all, a->surface_ids, (size_t)a->n * sizeof(uint32_t));
    size_t at = a->n;
    for (uint32_t i = 1; i < a->ngroups; i++) {
        memcpy(all + at, a->groups[i].ids, (size_t)a->groups[i].count * sizeof(uint32_t));
        at += a->groups[i].count;
    }
    qsort(all, at, sizeof *all, cmp_u32);
    for (size_t i = 1; i < at; i++)
        if (all[i] == all[i - 1]) {
            const uint32_t id = all[i];
            free(all);
            return ssk__fail(a, SSK_ERR_CORRUPT, off, "particle id %u belongs to two particles of the groups", id);
        }
    free(all);
    return SSK_OK;
}

/* The cursor state of each moving group, sized by its G. */
static int moving_state(ssk_archive *a) {
    uint32_t moving = 0;
    for (uint32_t i = 1; i < a->ngroups; i++) {
        ssk_group_data *g = &a->groups[i];
        if (!ssk__kind_moves(g->kind)) continue;
        /* file mode: the Kind read again (a file that changed since the scan) */
        if (g->kind != a->pgrp_kind[g->index] || moving >= a->nmoving)
            return ssk__fail(a, SSK_ERR_IO, (int64_t)a->pgrp[g->index].offset, "PGRP %u changed while it was read",
                             g->index);
        g->moving = moving++;
        if (!(g->res = ssk__residual_new(a, g->count, NULL, g->max_error))) return SSK_ERR_NO_MEMORY;
        if (!(g->pred64 = (double *)malloc((size_t)g->count * 3 * sizeof(double))))
            return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the prediction of group %u", i);
    }
    return SSK_OK;
}

int ssk__groups_open(ssk_archive *a) {
    a->groups = (ssk_group_data *)calloc((size_t)a->npgrp + 1, sizeof *a->groups);
    if (!a->groups) return ssk__fail(a, SSK_ERR_NO_MEMORY, -1, "cannot allocate the groups");
    /* "Without a Kind 0 PGRP the surface group is named surface ..., has no attribute and has the
     * bound of RSDL" */
    ssk_group_data *s = &a->groups[0];
    a->ngroups = 1;
    s->kind = SSK_KIND_SURFACE;
    s->count = a->n;
    s->max_error = a->has_residual ? a->max_error : 0.0;
    snprintf(s->name, sizeof s->name, "%s", SSK_SURFACE_NAME);
    s->ids = a->surface_ids;
    for (uint32_t i = 0; i < a->npgrp; i++) {
        const ssk_chunk *c = &a->pgrp[i];
        const uint8_t *p;
        uint8_t *own = NULL;
        /* memory mode: the scan has checked its CRC; file mode: read again and re-checked */
        int rc = a->file ? ssk__chunk_payload(a, c, ssk__chunk_name(SSK_C_PGRP), &p, &own) : SSK_OK;
        if (!a->file) p = a->mem + c->offset + SSK_CHUNK_HEAD;
        ssk_group_data g;
        memset(&g, 0, sizeof g);
        g.index = i;
        if (!rc) rc = parse_pgrp(a, i, p, c->length, c->offset + SSK_CHUNK_HEAD, &g);
        free(own);
        if (!rc) rc = pgrp_rules(a, i, &g, c->offset + SSK_CHUNK_HEAD);
        if (rc) {
            group_free(&g);
            return rc;
        }
        if (g.kind == SSK_KIND_SURFACE) {          /* the first PGRP names the surface */
            memcpy(s->name, g.name, sizeof s->name);
            s->attribute = g.attribute;
            s->index = i;
        } else {
            a->groups[a->ngroups++] = g;
        }
    }
    int rc = a->npgrp ? distinct_ids(a) : SSK_OK;
    return rc ? rc : moving_state(a);
}

/* The PBLK of moving group g in block `block`, so that frame `frame` (in block) can be made. */
static int load_pblk(ssk_archive *a, ssk_group_data *g, uint32_t block, int64_t frame) {
    return ssk__load_residual(a, g->res, &a->pblocks[(size_t)block * a->nmoving + g->moving], g->index, block, frame);
}

int ssk__verify_groups(ssk_archive *a, uint32_t block) {
    for (uint32_t i = 1; i < a->ngroups; i++) {
        ssk_group_data *g = &a->groups[i];
        int rc = g->res ? load_pblk(a, g, block, -1) : SSK_OK;
        if (rc) return rc;
    }
    return SSK_OK;
}

void ssk__groups_drop(ssk_archive *a) {
    for (uint32_t i = 1; i < a->ngroups; i++) ssk__residual_drop(a->groups[i].res);
}

int ssk__group_frame(ssk_archive *a, uint32_t group, uint32_t frame, float *out) {
    ssk_group_data *g = &a->groups[group];
    if (!g->res) {                                 /* Kind 3: "its Positions, for every f" */
        memcpy(out, g->positions, (size_t)g->count * 3 * sizeof(float));
        return SSK_OK;
    }
    /* the block's FBLK and RBLK (the motion of the frame), then the group's PBLK, as the reference
     * decoder reads them */
    const uint32_t block = ssk__block_of(a, frame);
    int rc = ssk__motion(a, frame);
    if (!rc) rc = load_pblk(a, g, block, frame - a->first_frame[block]);
    if (rc) return rc;
    ssk__skin64(g->positions, g->count, g->k, g->joints, g->w64, a->mat64, g->pred64);
    ssk__residual_frame(g->res, frame, g->pred64, out);
    return SSK_OK;
}
