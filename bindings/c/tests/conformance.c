/* conformance.c - runs tests/vectors/manifest.tsv against libstretchskin.
 *
 *   conformance VECTORS_DIR
 *
 * Valid vectors: open (from memory and from the file), decode ALL frames, compare the frames
 * listed in the manifest with NAME.expected.f32 within the spec's tolerance
 * tau_f = 1e-5 D + 1e-6 (X_f + T_f) (section 10): the manifest's `tau` column (one value per
 * listed frame, computed from the exact frames), or, in a manifest without that column, the
 * formula with X_f from the expected frame and T_f from this decoder's matrices. A vector with a residual layer (an RSDL chunk,
 * section 15) is held to tau_r = 2^-40 (V + X_f + T_f) plus one float32 ulp of the expected
 * value in every coordinate (the float64 prediction of section 10 "With a residual layer",
 * rounded to float32 once), and its float32 path (ssk_skin_frames + ssk_residual_frames, what a
 * GPU viewer adds) to tau_f + tau_r + one ulp. Every proper prefix gives TRUNCATED (each prefix
 * is copied into a buffer of exactly its size, so a sanitizer sees any read past it).
 * A vector with particle groups (spec section 16) has sidecars: NAME.groups.json (every group in
 * the decoder's list order, the surface first: name, kind, count, max_error, ids, attribute) and
 * NAME.groups.f32 (for each listed frame, each group after the surface, [G][3] float32), which
 * ssk_group_info and ssk_decode_group_frames must match (frames within the listed frame's tau;
 * the file path and random access give the same bytes); a vector without them has the surface
 * group alone.
 * Invalid vectors: open + decode all frames (the surface's, then each group's) gives exactly the
 * manifest's code, from memory and from the file, and so does ssk_verify.
 * Every vector's sha256 is checked against the manifest first. The valid vectors of released
 * versions (archive/MAJOR.MINOR/manifest.tsv) are decoded and compared too.
 * Ends with the line "N passed, M failed"; exit status 1 if any failed.
 */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <dirent.h>

#include "stretchskin.h"
#include "json.h"
#include "read_file.h"

static int passed, failed;
static const char *label = "";   /* "archive/1.0/" while an archived manifest runs */

static int cmp_str(const void *a, const void *b) { return strcmp(*(char *const *)a, *(char *const *)b); }

/* SHA-256 (FIPS 180-4), to check each vector against the manifest's sha256 column. */
static uint32_t ror(uint32_t x, int n) { return (x >> n) | (x << (32 - n)); }
static void sha256(const unsigned char *data, size_t len, char hex[65]) {
    static const uint32_t K[64] = {
        0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
        0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
        0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
        0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
        0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
        0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
        0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
        0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2};
    uint32_t h[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
    size_t total = ((len + 9 + 63) / 64) * 64;
    for (size_t off = 0; off < total; off += 64) {
        unsigned char blk[64];
        for (int i = 0; i < 64; i++) {
            size_t at = off + i;
            blk[i] = at < len ? data[at] : at == len ? 0x80 : 0;
        }
        if (off + 64 == total)
            for (int i = 0; i < 8; i++) blk[56 + i] = (unsigned char)(((uint64_t)len * 8) >> (56 - 8 * i));
        uint32_t w[64];
        for (int i = 0; i < 16; i++)
            w[i] = (uint32_t)blk[4 * i] << 24 | (uint32_t)blk[4 * i + 1] << 16 | (uint32_t)blk[4 * i + 2] << 8 | blk[4 * i + 3];
        for (int i = 16; i < 64; i++) {
            uint32_t s0 = ror(w[i - 15], 7) ^ ror(w[i - 15], 18) ^ (w[i - 15] >> 3);
            uint32_t s1 = ror(w[i - 2], 17) ^ ror(w[i - 2], 19) ^ (w[i - 2] >> 10);
            w[i] = w[i - 16] + s0 + w[i - 7] + s1;
        }
        uint32_t a = h[0], b = h[1], c = h[2], d = h[3], e = h[4], f = h[5], g = h[6], hh = h[7];
        for (int i = 0; i < 64; i++) {
            uint32_t t1 = hh + (ror(e, 6) ^ ror(e, 11) ^ ror(e, 25)) + ((e & f) ^ (~e & g)) + K[i] + w[i];
            uint32_t t2 = (ror(a, 2) ^ ror(a, 13) ^ ror(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
            hh = g, g = f, f = e, e = d + t1, d = c, c = b, b = a, a = t1 + t2;
        }
        h[0] += a, h[1] += b, h[2] += c, h[3] += d, h[4] += e, h[5] += f, h[6] += g, h[7] += hh;
    }
    for (int i = 0; i < 8; i++) snprintf(hex + 8 * i, 9, "%08x", h[i]);
}

static void result(int ok, const char *fmt, const char *name, const char *detail) {
    if (ok) passed++;
    else failed++;
    printf("%s %s %s%s%s%s\n", ok ? "PASS" : "FAIL", fmt, label, name, detail && *detail ? ": " : "", detail ? detail : "");
}

/* Every frame of every particle group after the surface, group by group (the order of
 * ssk-batch); returns the first failure code or 0. */
static int decode_groups(ssk_archive *a) {
    int rc = 0;
    for (uint32_t g = 1; rc == 0 && g < ssk_group_count(a); g++) {
        ssk_group info;
        ssk_group_info(a, g, &info);
        float *out = malloc((size_t)info.count * 3 * sizeof(float));
        for (uint32_t f = 0; f < ssk_frame_count(a) && rc == 0; f++) rc = ssk_decode_group_frames(a, g, f, 1, out);
        free(out);
    }
    return rc;
}

/* Opens from memory and decodes all frames of every group; returns the first failure code or 0.
 * *frames receives the malloc'ed surface positions [F][N][3] on success if non-NULL. */
static int decode_all(const unsigned char *data, size_t size, const ssk_limits *lim, ssk_archive **keep,
                      float **frames) {
    ssk_archive *a;
    int rc = ssk_open_memory(data, size, lim, &a);
    if (rc) return rc;
    size_t per = (size_t)ssk_vertex_count(a) * 3;
    uint32_t nf = ssk_frame_count(a);
    float *out = malloc(per * sizeof(float) * (frames ? nf : 1));
    for (uint32_t f = 0; f < nf && rc == 0; f++) rc = ssk_decode_frames(a, f, 1, out + (frames ? per * f : 0));
    if (rc == 0) rc = decode_groups(a);
    if (rc == 0 && frames) *frames = out;
    else free(out);
    if (keep && rc == 0) *keep = a;
    else ssk_close(a);
    return rc;
}

static int file_code(const char *path) {
    ssk_archive *a;
    int rc = ssk_open_file(path, NULL, &a);
    if (rc) return rc;
    size_t per = (size_t)ssk_vertex_count(a) * 3;
    float *out = malloc(per * sizeof(float));
    uint32_t nf = ssk_frame_count(a);
    for (uint32_t f = 0; f < nf && rc == 0; f++) rc = ssk_decode_frames(a, f, 1, out);
    free(out);
    if (rc == 0) rc = decode_groups(a);
    ssk_close(a);
    return rc;
}

/* Read a vector and check its sha256 against the manifest; on failure report it and return NULL. */
static unsigned char *load_vector(const char *dir, const char *rel, const char *sha, const char *kind,
                                  char *path, size_t path_size, size_t *size) {
    char detail[512];
    snprintf(path, path_size, "%s/%s", dir, rel);
    unsigned char *data = read_all(path, size);
    if (!data) {
        result(0, kind, rel, "cannot read the vector");
        return NULL;
    }
    char hex[65];
    sha256(data, *size, hex);
    if (sha && strcmp(hex, sha) != 0) {
        snprintf(detail, sizeof detail, "sha256 %s, the manifest says %s", hex, sha);
        result(0, kind, rel, detail);
        free(data);
        return NULL;
    }
    return data;
}

/* path with its extension ".ssk" replaced by `ext`, into out. */
static void sibling(const char *path, const char *ext, char *out, size_t size) {
    const char *dot = strrchr(path, '.');
    snprintf(out, size, "%.*s%s", (int)(dot ? dot - path : (long)strlen(path)), path, ext);
}

/* Group `g`'s info against its sidecar entry e; 0 with the reason in why when they differ. */
static int group_matches(const ssk_group *info, uint32_t g, const json *e, char *why, size_t size) {
    const json *name = json_get(e, "name"), *kind = json_get(e, "kind"), *count = json_get(e, "count"),
               *bound = json_get(e, "max_error"), *ids = json_get(e, "ids"), *attr = json_get(e, "attribute");
    if (!name || name->type != JSON_STRING || !kind || !count || !bound || !ids || ids->type != JSON_ARRAY || !attr)
        return snprintf(why, size, "group %u: the sidecar entry lacks a field", g), 0;
    if (strcmp(name->string, info->name) != 0)
        return snprintf(why, size, "group %u is named '%s', the sidecar says '%s'", g, info->name, name->string), 0;
    if (info->kind != (int)kind->number || info->count != (uint32_t)count->number || info->max_error != bound->number)
        return snprintf(why, size, "group %u (%s): kind %d, count %u, max_error %.17g; the sidecar says %g, %g, %.17g", g,
                        info->name, info->kind, info->count, info->max_error, kind->number, count->number,
                        bound->number), 0;
    if (ids->count != info->count) return snprintf(why, size, "group %u: the sidecar lists %zu ids", g, ids->count), 0;
    for (uint32_t i = 0; i < info->count; i++)
        if ((double)info->ids[i] != ids->items[i].number)
            return snprintf(why, size, "group %u (%s): id %u is %u, the sidecar says %.0f", g, info->name, i,
                            info->ids[i], ids->items[i].number), 0;
    if ((attr->type == JSON_NULL) != (info->attribute == NULL) || (attr->type == JSON_ARRAY && attr->count != info->count))
        return snprintf(why, size, "group %u (%s): the attribute is %s, the sidecar has %s", g, info->name,
                        info->attribute ? "present" : "absent", attr->type == JSON_NULL ? "null" : "values"), 0;
    for (uint32_t i = 0; info->attribute && i < info->count; i++)
        if (info->attribute[i] != (float)attr->items[i].number)
            return snprintf(why, size, "group %u (%s): attribute %u is %.9g, the sidecar says %.9g", g, info->name, i,
                            info->attribute[i], attr->items[i].number), 0;
    return 1;
}

/* The groups of valid vector `path` (open as a) against its sidecars; 1 when they agree. Appends
 * what was checked to detail, or writes there why not. */
static int check_groups(ssk_archive *a, const char *path, const char *frames_list, const char *tau_list,
                        char *detail, size_t dsize) {
    char jpath[1024], fpath[1024], why[400] = "";
    sibling(path, ".groups.json", jpath, sizeof jpath);
    sibling(path, ".groups.f32", fpath, sizeof fpath);
    const uint32_t ng = ssk_group_count(a), nf = ssk_frame_count(a);
    ssk_group info;
    size_t jsize, fsize;
    unsigned char *text = read_all(jpath, &jsize);
    if (!text) {                                  /* no sidecar: the surface group alone */
        int ok = ng == 1 && ssk_group_info(a, 0, &info) == SSK_OK && strcmp(info.name, "surface") == 0 &&
                 info.kind == SSK_GROUP_SURFACE && info.count == ssk_vertex_count(a) && !info.attribute;
        if (!ok) snprintf(detail, dsize, "a file without sidecars has %u groups, or its surface group is not as the spec says", ng);
        return ok;
    }
    char *doc = malloc(jsize + 1);
    memcpy(doc, text, jsize);
    doc[jsize] = 0;
    free(text);
    json root;
    const json *list = NULL;
    int ok = json_parse(doc, &root);
    free(doc);
    if (!ok) {
        snprintf(detail, dsize, "cannot parse %s", jpath);
        return 0;
    }
    list = json_get(&root, "groups");
    if (!list || list->type != JSON_ARRAY || list->count != ng) {
        snprintf(why, sizeof why, "%u groups, the sidecar lists %zu", ng, list ? list->count : 0);
        ok = 0;
    }
    size_t per_frame = 0;                         /* floats of one frame of all groups after the surface */
    for (uint32_t g = 0; ok && g < ng; g++) {
        ok = ssk_group_info(a, g, &info) == SSK_OK && group_matches(&info, g, &list->items[g], why, sizeof why);
        if (g) per_frame += (size_t)info.count * 3;
    }
    json_free(&root);
    float *expected = ok ? (float *)read_all(fpath, &fsize) : NULL;
    if (ok && !expected) snprintf(why, sizeof why, "cannot read %s", fpath), ok = 0;
    float *got = malloc((per_frame ? per_frame : 1) * sizeof(float)), *again = malloc((per_frame ? per_frame : 1) * sizeof(float));
    /* each listed frame of each group after the surface within the frame's tau */
    double worst = 0;
    int frames = 0;
    for (const char *s = frames_list; ok && *s; frames++) {
        char *end;
        const unsigned long f = strtoul(s, &end, 10);
        s = *end == ',' ? end + 1 : end;
        const double tau = tau_list ? strtod(tau_list, &end) : 0;
        if (tau_list) tau_list = *end == ',' ? end + 1 : end;
        if (f >= nf || !(tau > 0) || (size_t)(frames + 1) * per_frame * 4 > fsize) {
            snprintf(why, sizeof why, "frame %lu: no tau, or %s is too short", f, fpath);
            ok = 0;
            break;
        }
        const float *e = expected + (size_t)frames * per_frame;
        float *o = got;
        for (uint32_t g = 1; ok && g < ng; g++) {
            ssk_group_info(a, g, &info);
            if (ssk_decode_group_frames(a, g, (uint32_t)f, 1, o) != SSK_OK) {
                snprintf(why, sizeof why, "frame %lu group %u: %s", f, g, ssk_error_message());
                ok = 0;
                break;
            }
            for (size_t i = 0; i < (size_t)info.count * 3; i++) {
                const double ratio = fabs((double)o[i] - e[i]) / tau;
                if (!(ratio <= 1)) {
                    snprintf(why, sizeof why, "frame %lu group %u (%s) particle %zu: error %.3g > tau %.3g", f, g,
                             info.name, i / 3, fabs((double)o[i] - e[i]), tau);
                    ok = 0;
                    break;
                }
                if (ratio > worst) worst = ratio;
            }
            e += (size_t)info.count * 3;
            o += (size_t)info.count * 3;
        }
    }
    if (ok && (size_t)frames * per_frame * 4 != fsize)
        snprintf(why, sizeof why, "%s holds %zu bytes, %d frames listed", fpath, fsize, frames), ok = 0;
    /* every frame of every group decodes; the file path, read last frame first, gives the same bytes */
    ssk_archive *b = NULL;
    if (ok && ssk_open_file(path, NULL, &b) != SSK_OK) snprintf(why, sizeof why, "file mode: %s", ssk_error_message()), ok = 0;
    for (uint32_t g = 1; ok && g < ng; g++) {
        ssk_group_info(a, g, &info);
        const size_t per = (size_t)info.count * 3;
        for (uint32_t i = 0; ok && i < nf; i++) {
            const uint32_t f = nf - 1 - i;
            if (ssk_decode_group_frames(a, g, f, 1, got) || ssk_decode_group_frames(b, g, f, 1, again) ||
                memcmp(got, again, per * sizeof(float)) != 0)
                snprintf(why, sizeof why, "group %u frame %u: file mode differs from memory mode (%s)", g, f,
                         ssk_error_message()), ok = 0;
        }
    }
    ssk_close(b);
    free(got);
    free(again);
    free(expected);
    if (!ok) {
        snprintf(detail, dsize, "groups: %s", why);
        return 0;
    }
    char more[160];
    snprintf(more, sizeof more, "%sgroups: %u after the surface, max err/tau %.2g", *detail ? "; " : "", ng - 1, worst);
    if (strlen(detail) + strlen(more) < dsize) strcat(detail, more);
    return 1;
}

static void check_valid(const char *dir, const char *rel, const char *frames_list, const char *tau_list,
                        const char *sha, int prefixes) {
    char path[1024], exp[1024], detail[512] = "";
    const char *const taus = tau_list;  /* tau_list is consumed by the frames below */
    size_t size;
    unsigned char *data = load_vector(dir, rel, sha, "valid", path, sizeof path, &size);
    if (!data) return;
    ssk_archive *a = NULL;
    float *frames = NULL;
    int rc = decode_all(data, size, NULL, &a, &frames);
    if (rc) {
        snprintf(detail, sizeof detail, "decode failed: %s", ssk_error_message());
        result(0, "valid", rel, detail);
        free(data);
        return;
    }
    uint32_t n = ssk_vertex_count(a), nf = ssk_frame_count(a);
    size_t per = (size_t)n * 3;
    /* D: diagonal of the bounding box of the rest positions */
    const float *rest = ssk_rest_positions(a);
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (size_t i = 0; i < n; i++)
        for (int c = 0; c < 3; c++) {
            if (rest[3 * i + c] < lo[c]) lo[c] = rest[3 * i + c];
            if (rest[3 * i + c] > hi[c]) hi[c] = rest[3 * i + c];
        }
    double diag = sqrt((hi[0] - lo[0]) * (hi[0] - lo[0]) + (hi[1] - lo[1]) * (hi[1] - lo[1]) +
                       (hi[2] - lo[2]) * (hi[2] - lo[2]));
    /* expected frames */
    strcpy(exp, path);
    char *dot = strrchr(exp, '.');
    strcpy(dot, ".expected.f32");
    size_t esize;
    unsigned char *ebytes = read_all(exp, &esize);
    int ok = ebytes != NULL;
    if (!ok) snprintf(detail, sizeof detail, "cannot read %s", exp);
    const int residual = ssk_has_residual(a);
    double vmax = 0;                     /* V: the largest absolute rest coordinate */
    for (size_t i = 0; i < per; i++) vmax = fmax(vmax, fabs(rest[i]));
    uint32_t nb = ssk_bone_count(a);
    double *mat = malloc((size_t)nb * 12 * sizeof(double));
    float *skin = malloc(per * sizeof(float)), *res = malloc(per * sizeof(float));
    int count = 0;
    size_t exact = 0;                    /* residual vectors: coordinates bit-equal to the expected */
    for (const char *s = frames_list; ok && *s; count++) {
        char *end;
        unsigned long f = strtoul(s, &end, 10);
        s = *end == ',' ? end + 1 : end;
        if (f >= nf || (size_t)(count + 1) * per * 4 > esize) {
            ok = 0;
            snprintf(detail, sizeof detail, "frame %lu / expected file size %zu do not fit", f, esize);
            break;
        }
        const float *e = (const float *)ebytes + (size_t)count * per, *g = frames + f * per;
        /* X_f: the largest absolute coordinate of the frame; T_f: of the columns t_j - A_j p_j */
        double xf = 0, tf = 0;
        for (size_t i = 0; i < per; i++)
            if (fabs(e[i]) > xf) xf = fabs(e[i]);
        if (ssk_bone_matrices_f64(a, (uint32_t)f, mat) != SSK_OK) {
            ok = 0;
            snprintf(detail, sizeof detail, "frame %lu: ssk_bone_matrices_f64: %s", f, ssk_error_message());
            break;
        }
        for (uint32_t j = 0; j < nb; j++)
            for (int r = 0; r < 3; r++) tf = fmax(tf, fabs(mat[12 * j + 4 * r + 3]));
        double tau_f = 1e-5 * diag + 1e-6 * (xf + tf);
        const double tau_r = ldexp(vmax + xf + tf, -40);
        if (tau_list) {
            char *tau_end;
            tau_f = strtod(tau_list, &tau_end);
            if (tau_end == tau_list || !(tau_f > 0)) {
                ok = 0;
                snprintf(detail, sizeof detail, "frame %lu: the manifest's tau column has no value for it", f);
                break;
            }
            tau_list = *tau_end == ',' ? tau_end + 1 : tau_end;
        }
        /* ratio of each coordinate's error to its tolerance: tau_f, or tau_r + 1 ulp */
        double worst = 0, worst_err = 0, worst_tau = 0;
        size_t at = 0;
        for (size_t i = 0; i < per; i++) {
            double d = fabs((double)g[i] - (double)e[i]);
            double tau = residual ? tau_r + (nextafterf(fabsf(e[i]), INFINITY) - fabsf(e[i])) : tau_f;
            double ratio = isnan(d) ? INFINITY : d / tau;
            exact += g[i] == e[i];
            if (!(ratio <= worst)) {
                worst = ratio, worst_err = d, worst_tau = tau;
                at = i;
            }
        }
        if (!(worst <= 1)) {
            ok = 0;
            snprintf(detail, sizeof detail, "frame %lu vertex %zu: error %.3g > %s %.3g", f, at / 3, worst_err,
                     residual ? "tau_r + 1 ulp" : "tau", worst_tau);
            break;
        }
        if (worst > 0) {
            char more[96];
            snprintf(more, sizeof more, "%sf%lu %.2g", count ? ", " : residual ? "max err/(tau_r + ulp): " : "max err/tau: ",
                     f, worst);
            if (strlen(detail) + strlen(more) < sizeof detail) strcat(detail, more);
        }
        /* the float32 path of a residual vector: skinned in float32, plus the residual */
        if (residual) {
            if (ssk_skin_frames(a, (uint32_t)f, 1, skin) || ssk_residual_frames(a, (uint32_t)f, 1, res)) {
                ok = 0;
                snprintf(detail, sizeof detail, "frame %lu: %s", f, ssk_error_message());
                break;
            }
            for (size_t i = 0; i < per && ok; i++) {
                double d = fabs((double)(skin[i] + res[i]) - (double)e[i]);
                double tau = tau_f + tau_r + (nextafterf(fabsf(e[i]), INFINITY) - fabsf(e[i]));
                if (!(d <= tau)) {
                    ok = 0;
                    snprintf(detail, sizeof detail,
                             "frame %lu vertex %zu: float32 skin + residual is off by %.3g > tau_f + tau_r + ulp %.3g",
                             f, i / 3, d, tau);
                }
            }
        }
    }
    free(mat);
    free(skin);
    free(res);
    if (ok && residual) {
        char more[160];
        snprintf(more, sizeof more, "%sresidual layer (Max_Error %g): %zu of %zu coordinates bit-equal to the expected",
                 *detail ? "; " : "", ssk_max_error(a), exact, (size_t)count * per);
        if (strlen(detail) + strlen(more) < sizeof detail) strcat(detail, more);
    }
    if (ok && (size_t)count * per * 4 != esize) {
        ok = 0;
        snprintf(detail, sizeof detail, "expected file holds %zu bytes, %d frames listed", esize, count);
    }
    /* particle groups: the sidecars, or the surface group alone */
    if (ok) ok = check_groups(a, path, frames_list, taus, detail, sizeof detail);
    /* the file path gives the same frames */
    if (ok) {
        ssk_archive *b;
        rc = ssk_open_file(path, NULL, &b);
        float *one = malloc(per * sizeof(float));
        for (uint32_t f = 0; rc == 0 && f < nf; f++) {
            rc = ssk_decode_frames(b, f, 1, one);
            if (rc == 0 && memcmp(one, frames + f * per, per * sizeof(float)) != 0) rc = 1;
        }
        /* random access: last frame first, then frame 0 */
        if (rc == 0 && (rc = ssk_decode_frames(b, nf - 1, 1, one)) == 0)
            rc = memcmp(one, frames + (size_t)(nf - 1) * per, per * 4) ? 1 : 0;
        if (rc == 0 && (rc = ssk_decode_frames(b, 0, 1, one)) == 0) rc = memcmp(one, frames, per * 4) ? 1 : 0;
        free(one);
        if (rc) {
            ok = 0;
            snprintf(detail, sizeof detail, "file mode differs from memory mode (%d)", rc);
        }
        if (b) ssk_close(b);
    }
    result(ok, "valid", rel, detail);
    free(ebytes);
    free(frames);
    ssk_close(a);

    /* every proper prefix is TRUNCATED */
    if (!prefixes) {
        free(data);
        return;
    }
    size_t bad = 0, first_bad = 0;
    int bad_code = 0;
    for (size_t len = 0; len < size; len++) {
        unsigned char *copy = malloc(len ? len : 1);
        memcpy(copy, data, len);
        int code = decode_all(len ? copy : NULL, len, NULL, NULL, NULL);
        free(copy);
        if (code != SSK_ERR_TRUNCATED) {
            if (!bad++) {
                first_bad = len;
                bad_code = code;
            }
        }
    }
    if (bad)
        snprintf(detail, sizeof detail, "%zu of %zu prefixes not TRUNCATED, first of length %zu gave %s", bad, size,
                 first_bad, ssk_error_name(bad_code));
    else
        snprintf(detail, sizeof detail, "%zu prefixes", size);
    result(bad == 0, "prefixes", rel, detail);
    free(data);
}

static void check_invalid(const char *dir, const char *rel, int code, const char *name, const char *sha) {
    char path[1024], detail[512];
    size_t size;
    unsigned char *data = load_vector(dir, rel, sha, "invalid", path, sizeof path, &size);
    if (!data) return;
    unsigned char *copy = malloc(size ? size : 1);
    memcpy(copy, data, size);
    int got = decode_all(size ? copy : NULL, size, NULL, NULL, NULL);
    const char *msg = ssk_error_message();
    char msgcopy[400];
    snprintf(msgcopy, sizeof msgcopy, "%s", msg);
    int got_file = file_code(path);
    ssk_archive *v = NULL;
    int got_verify = ssk_open_memory(copy, size, NULL, &v);
    if (got_verify == 0) got_verify = ssk_verify(v);
    ssk_close(v);
    int ok = got == -code && got_file == -code && got_verify == -code;
    if (ok) snprintf(detail, sizeof detail, "%s", msgcopy);
    else
        snprintf(detail, sizeof detail, "expected %s, got %s (file: %s, ssk_verify: %s) %s", name, ssk_error_name(got),
                 ssk_error_name(got_file), ssk_error_name(got_verify), msgcopy);
    result(ok, "invalid", rel, detail);
    free(copy);
    free(data);
}

/* From Version_Minor 2 (specification 1.2) every zstd frame must carry a content checksum. */
#define MINOR_ZSTD_CHECKSUM 2

/* A valid vector of a release before 1.2 whose header claims minor 2 or later (minor-version.ssk)
 * was written without zstd checksums: CORRUPT since 1.2, with a message saying why. */
static void check_pre_checksum(const char *dir, const char *rel, const char *sha) {
    char path[1024], detail[512];
    size_t size;
    unsigned char *data = load_vector(dir, rel, sha, "valid", path, sizeof path, &size);
    if (!data) return;
    int got = decode_all(data, size, NULL, NULL, NULL);
    const int ok = got == SSK_ERR_CORRUPT && strstr(ssk_error_message(), "required from specification 1.2");
    snprintf(detail, sizeof detail, "%s as a pre-1.2 file claiming minor %u: %s", ok ? "CORRUPT" : "expected CORRUPT",
             data[9], ssk_error_message());
    result(ok, "valid", rel, detail);
    free(data);
}

/* A few API checks on one valid vector: caller limits, argument errors, matrices vs frames. */
static void check_api(const char *dir) {
    char path[1024], detail[256] = "";
    snprintf(path, sizeof path, "%s/valid/worm-100.ssk", dir);
    size_t size;
    unsigned char *data = read_all(path, &size);
    if (!data) {
        result(0, "api", "worm-100", "cannot read");
        return;
    }
    int ok = 1;
    ssk_limits lim;
    ssk_limits_default(&lim);
    lim.max_vertices = 1000;
    ssk_archive *a;
    if (ssk_open_memory(data, size, &lim, &a) != SSK_ERR_LIMIT) ok = 0, strcat(detail, "max_vertices ");
    ssk_limits_default(&lim);
    lim.max_block_frames = 8;
    if (ssk_open_memory(data, size, &lim, &a) != SSK_ERR_LIMIT) ok = 0, strcat(detail, "max_block_frames ");
    ssk_limits_default(&lim);
    lim.max_chunk_length = 100;
    if (ssk_open_memory(data, size, &lim, &a) != SSK_ERR_LIMIT) ok = 0, strcat(detail, "max_chunk_length ");
    ssk_limits_default(&lim);
    lim.max_decompressed = 100;
    if (ssk_open_memory(data, size, &lim, &a) != SSK_ERR_LIMIT) ok = 0, strcat(detail, "max_decompressed ");
    ssk_limits_default(&lim);
    lim.max_vertices = 0xffffffffu;     /* above the hard limit: clamped, still opens */
    if (ssk_open_memory(data, size, &lim, &a) != SSK_OK) {
        ok = 0, strcat(detail, "clamp ");
    } else {
        uint32_t n = ssk_vertex_count(a), b = ssk_bone_count(a), k = ssk_influence_count(a);
        uint32_t nf = ssk_frame_count(a);
        float *pos = malloc((size_t)n * 3 * sizeof(float)), *mat = malloc((size_t)b * 12 * sizeof(float));
        if (ssk_decode_frames(a, nf, 1, pos) != SSK_ERR_ARGUMENT) ok = 0, strcat(detail, "range ");
        if (ssk_bone_matrices(a, nf, mat) != SSK_ERR_ARGUMENT) ok = 0, strcat(detail, "range2 ");
        /* GPU-style skinning with the matrices equals ssk_decode_frames */
        uint32_t f = nf / 2;
        if (ssk_bone_matrices(a, f, mat) || ssk_decode_frames(a, f, 1, pos)) ok = 0, strcat(detail, "decode ");
        const float *rest = ssk_rest_positions(a), *w = ssk_skin_weights(a);
        const uint16_t *j = ssk_skin_joints(a);
        double worst = 0;
        for (uint32_t i = 0; i < n; i++)
            for (int c = 0; c < 3; c++) {
                double v = 0;
                for (uint32_t e = 0; e < k; e++) {
                    const float *m = mat + 12 * j[i * k + e] + 4 * c;
                    v += w[i * k + e] * (m[0] * rest[3 * i] + m[1] * rest[3 * i + 1] + m[2] * rest[3 * i + 2] + m[3]);
                }
                if (fabs(v - pos[3 * i + c]) > worst) worst = fabs(v - pos[3 * i + c]);
            }
        if (worst > 1e-4) ok = 0, strcat(detail, "matrices ");
        double t[2];
        if (ssk_frame_times(a, 0, 2, t) || !(t[1] > t[0])) ok = 0, strcat(detail, "times ");
        free(pos);
        free(mat);
        ssk_close(a);
    }
    if (ssk_open_memory(NULL, 5, NULL, &a) != SSK_ERR_ARGUMENT) ok = 0, strcat(detail, "null ");
    if (ssk_open_file("/nonexistent/x.ssk", NULL, &a) != SSK_ERR_IO) ok = 0, strcat(detail, "io ");
    result(ok, "api", "limits, arguments, matrices", detail);
    free(data);
}

/* The columns a manifest row is read by, found by name in its header line; tau is optional
 * (manifests before specification 1.2 lack it). */
enum { COL_PATH, COL_EXPECT, COL_CODE, COL_ERROR, COL_FRAMES, COL_SHA256, COL_TAU, COL_COUNT };
static const char *const COLUMN_NAMES[COL_COUNT] = {"path", "expect", "code", "error", "frames", "sha256", "tau"};
#define MAX_COLUMNS 16

/* Splits a tab-separated line in place into at most MAX_COLUMNS fields; returns their count. */
static int split_tabs(char *line, char *field[MAX_COLUMNS]) {
    int count = 0;
    for (char *s = line; s && count < MAX_COLUMNS;) {
        field[count++] = s;
        s = strchr(s, '\t');
        if (s) *s++ = 0;
    }
    return count;
}

/* Runs one manifest; archive copies (archived_minor >= 0: the minor version of their release)
 * skip the prefix test (same bytes as when they were current). Returns 0, or -1 if the
 * manifest cannot be read. */
static int run_manifest(const char *dir, int archived_minor) {
    const int archived = archived_minor >= 0;
    char mpath[1024];
    snprintf(mpath, sizeof mpath, "%s/manifest.tsv", dir);
    FILE *m = fopen(mpath, "r");
    if (!m) return -1;
    char line[8192], *field[MAX_COLUMNS];
    int at[COL_COUNT];
    if (!fgets(line, sizeof line, m)) {
        fclose(m);
        return -1;
    }
    line[strcspn(line, "\r\n")] = 0;
    const int header = split_tabs(line, field);
    for (int c = 0; c < COL_COUNT; c++) {
        at[c] = -1;
        for (int i = 0; i < header; i++)
            if (strcmp(field[i], COLUMN_NAMES[c]) == 0) at[c] = i;
        if (at[c] < 0 && c != COL_TAU) {
            result(0, "manifest", mpath, "the header line lacks a column");
            fclose(m);
            return 0;
        }
    }
    while (fgets(line, sizeof line, m)) {
        line[strcspn(line, "\r\n")] = 0;
        if (!*line) continue;
        const int count = split_tabs(line, field);
        if (count != header) {
            result(0, "manifest", field[0], "malformed row");
            continue;
        }
        const char *tau = at[COL_TAU] >= 0 && strcmp(field[at[COL_TAU]], "-") != 0 ? field[at[COL_TAU]] : NULL;
        const char *rel = field[at[COL_PATH]];
        char vpath[1024];
        snprintf(vpath, sizeof vpath, "%s/%s", dir, rel);
        FILE *v = archived && archived_minor < MINOR_ZSTD_CHECKSUM ? fopen(vpath, "rb") : NULL;
        unsigned char head[10] = {0};
        const int claims_checksums = v && fread(head, 1, sizeof head, v) == sizeof head && head[9] >= MINOR_ZSTD_CHECKSUM;
        if (v) fclose(v);
        if (strcmp(field[at[COL_EXPECT]], "ok") == 0 && claims_checksums)
            check_pre_checksum(dir, rel, field[at[COL_SHA256]]);
        else if (strcmp(field[at[COL_EXPECT]], "ok") == 0)
            check_valid(dir, field[at[COL_PATH]], field[at[COL_FRAMES]], tau, field[at[COL_SHA256]], !archived);
        else
            check_invalid(dir, field[at[COL_PATH]], atoi(field[at[COL_CODE]]), field[at[COL_ERROR]],
                          field[at[COL_SHA256]]);
    }
    fclose(m);
    return 0;
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: conformance VECTORS_DIR\n");
        return 2;
    }
    const char *dir = argv[1];
    if (run_manifest(dir, -1) != 0) {
        fprintf(stderr, "cannot read %s/manifest.tsv\n", dir);
        printf("0 passed, 1 failed\n");
        return 1;
    }
    /* archive/MAJOR.MINOR/: valid vectors of released versions, which must keep decoding */
    char apath[1024];
    snprintf(apath, sizeof apath, "%s/archive", dir);
    DIR *d = opendir(apath);
    if (d) {
        char *names[64];
        int count = 0;
        struct dirent *e;
        while ((e = readdir(d)) && count < 64)
            if (e->d_name[0] != '.') names[count++] = strdup(e->d_name);
        closedir(d);
        qsort(names, (size_t)count, sizeof names[0], cmp_str);
        for (int i = 0; i < count; i++) {
            char sub[1200];
            char lab[300];
            snprintf(sub, sizeof sub, "%s/%s", apath, names[i]);
            snprintf(lab, sizeof lab, "archive/%s/", names[i]);
            label = lab;
            const char *dot = strchr(names[i], '.');
            if (run_manifest(sub, dot ? atoi(dot + 1) : 0) != 0) result(0, "manifest", sub, "cannot read its manifest.tsv");
            label = "";
            free(names[i]);
        }
    }
    check_api(dir);
    printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
