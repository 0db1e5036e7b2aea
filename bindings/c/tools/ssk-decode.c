/* ssk-decode - decode a stretchskin archive to raw little-endian float32 frames.
 *
 *   ssk-decode IN.ssk OUT.f32 [--frames A:B] [--skin-only | --group NAME]
 *
 * Writes frames A..B-1 (default: all) frame-major as [B - A][N][3] float32 little-endian: the
 * decoded positions (with a residual layer, spec section 15, every coordinate within the file's
 * Max_Error of the original), or with --skin-only the skinned prediction without the residual
 * (ssk_skin_frames; the same as without it for a file without a residual layer). With --group
 * NAME, the frames of the particle group of that name instead (spec section 16, as [B - A][G][3]
 * in group order; the surface group is the default output); an unknown NAME is a usage error,
 * whose message lists the file's groups.
 * A:B is a half-open range; either end may be left out (":10", "5:"). Exit status: 0 on
 * success, the spec's positive error code (1..10) when the archive fails to decode (the
 * message on stderr), 64 for a usage error, 74 when the input cannot be read or the output
 * cannot be written. OUT.f32 may be "-" for standard output.
 *
 * The frames go to a temporary file in OUT's folder, renamed over OUT only when every frame
 * is written: on any failure (or SIGINT, SIGTERM, SIGHUP) the temporary is removed and an
 * existing OUT keeps its bytes. A new OUT gets the mode fopen would give (0666 less the
 * umask), a replaced one keeps its mode.
 */
#define _POSIX_C_SOURCE 200809L

#include <errno.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "stretchskin.h"
#include "f32le.h"

static int usage(const char *why) {
    if (why) fprintf(stderr, "ssk-decode: %s\n", why);
    fprintf(stderr, "usage: ssk-decode IN.ssk OUT.f32 [--frames A:B] [--skin-only | --group NAME]\n");
    return 64;
}

static int parse_u32(const char *s, size_t len, uint32_t *out) {
    if (len == 0 || len > 10) return 0;
    uint64_t v = 0;
    for (size_t i = 0; i < len; i++) {
        if (s[i] < '0' || s[i] > '9') return 0;
        v = v * 10 + (uint64_t)(s[i] - '0');
    }
    if (v > 0xffffffffu) return 0;
    *out = (uint32_t)v;
    return 1;
}

/* The temporary output, removed by the signal handler too (unlink is async-signal-safe). */
static char *tmp_path;
static volatile sig_atomic_t tmp_live;

static void on_signal(int sig) {
    if (tmp_live) unlink(tmp_path);
    signal(sig, SIG_DFL);
    raise(sig);
}

/* Creates the temporary file next to `path` ("DIR/.NAME.part.XXXXXX"), with the mode OUT will
 * have. Returns the open stream, or NULL with errno set. */
static FILE *open_temporary(const char *path) {
    const char *slash = strrchr(path, '/');
    size_t dir = slash ? (size_t)(slash - path) + 1 : 0;
    tmp_path = (char *)malloc(strlen(path) + 16);
    if (!tmp_path) return NULL;
    sprintf(tmp_path, "%.*s.%s.part.XXXXXX", (int)dir, path, path + dir);
    struct stat st;
    mode_t mode;
    if (stat(path, &st) == 0) {
        mode = st.st_mode & 07777;
    } else {
        mode_t mask = umask(0);
        umask(mask);
        mode = 0666 & ~mask;
    }
    int fd = mkstemp(tmp_path);
    if (fd < 0) return NULL;
    tmp_live = 1;
    FILE *f = NULL;
    if (fchmod(fd, mode) != 0 || !(f = fdopen(fd, "wb"))) {
        int e = errno;
        close(fd);
        unlink(tmp_path);
        tmp_live = 0;
        errno = e;
    }
    return f;
}

/* Writes frames first..stop-1 of group `group` to out (the skinned prediction alone with
 * skin_only); returns the exit status. */
static int write_frames(ssk_archive *a, const char *in, const char *outp, FILE *out, uint32_t first,
                        uint32_t stop, int skin_only, uint32_t group) {
    ssk_group info;
    ssk_group_info(a, group, &info);
    size_t per = (size_t)info.count * 3;
    float *buf = (float *)malloc(per * sizeof(float));
    if (!buf) {
        fprintf(stderr, "ssk-decode: out of memory\n");
        return 74;
    }
    int status = 0;
    for (uint32_t f = first; status == 0 && f < stop; f++) {
        int rc = skin_only ? ssk_skin_frames(a, f, 1, buf) : ssk_decode_group_frames(a, group, f, 1, buf);
        if (rc) {
            fprintf(stderr, "ssk-decode: %s: %s\n", in, ssk_archive_error_message(a));
            status = rc >= -10 ? -rc : 74;
            break;
        }
        if (!ssk_write_f32le(out, buf, per)) {
            fprintf(stderr, "ssk-decode: cannot write %s: %s\n", outp, strerror(errno));
            status = 74;
        }
    }
    free(buf);
    return status;
}

/* The list index of the group named `name`, or -1 (the file's group names on stderr). */
static int64_t find_group(ssk_archive *a, const char *name) {
    ssk_group info;
    for (uint32_t g = 0; g < ssk_group_count(a); g++)
        if (ssk_group_info(a, g, &info) == SSK_OK && strcmp(info.name, name) == 0) return g;
    fprintf(stderr, "ssk-decode: no group named '%s'; the file's groups:", name);
    for (uint32_t g = 0; g < ssk_group_count(a); g++)
        if (ssk_group_info(a, g, &info) == SSK_OK) fprintf(stderr, "%s '%s'", g ? "," : "", info.name);
    fprintf(stderr, "\n");
    return -1;
}

int main(int argc, char **argv) {
    const char *in = NULL, *outp = NULL, *range = NULL, *group_name = NULL;
    int skin_only = 0;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--skin-only") == 0) {
            skin_only = 1;
        } else if (strcmp(argv[i], "--group") == 0) {
            if (++i >= argc) return usage("--group needs a NAME");
            group_name = argv[i];
        } else if (strncmp(argv[i], "--group=", 8) == 0) {
            group_name = argv[i] + 8;
        } else if (strcmp(argv[i], "--frames") == 0) {
            if (++i >= argc) return usage("--frames needs A:B");
            range = argv[i];
        } else if (strncmp(argv[i], "--frames=", 9) == 0) {
            range = argv[i] + 9;
        } else if (strcmp(argv[i], "-h") == 0 || strcmp(argv[i], "--help") == 0) {
            printf("usage: ssk-decode IN.ssk OUT.f32 [--frames A:B] [--skin-only | --group NAME]\n");
            return 0;
        } else if (!in) {
            in = argv[i];
        } else if (!outp) {
            outp = argv[i];
        } else {
            return usage("too many arguments");
        }
    }
    if (!in || !outp) return usage("expected IN.ssk and OUT.f32");
    if (skin_only && group_name) return usage("--skin-only and --group exclude each other");
    const int to_stdout = strcmp(outp, "-") == 0;
    struct stat st;
    if (!to_stdout && stat(outp, &st) == 0 && S_ISDIR(st.st_mode)) {
        fprintf(stderr, "ssk-decode: cannot write %s: it is a directory\n", outp);
        return 74;
    }
    ssk_archive *a;
    int rc = ssk_open_file(in, NULL, &a);
    if (rc) {
        /* an IO message names the file and the reason itself */
        if (rc == SSK_ERR_IO) fprintf(stderr, "ssk-decode: %s\n", ssk_error_message());
        else fprintf(stderr, "ssk-decode: %s: %s\n", in, ssk_error_message());
        return rc >= -10 ? -rc : 74;
    }
    uint32_t nf = ssk_frame_count(a), first = 0, stop = nf;
    if (range) {
        const char *colon = strchr(range, ':');
        if (!colon) {
            ssk_close(a);
            return usage("--frames expects A:B");
        }
        size_t la = (size_t)(colon - range), lb = strlen(colon + 1);
        if ((la && !parse_u32(range, la, &first)) || (lb && !parse_u32(colon + 1, lb, &stop)) || first > stop ||
            stop > nf) {
            fprintf(stderr, "ssk-decode: --frames %s is not a range within 0:%u\n", range, nf);
            ssk_close(a);
            return 64;
        }
    }
    int64_t group = group_name ? find_group(a, group_name) : 0;
    if (group < 0) {
        ssk_close(a);
        return 64;
    }
    if (!to_stdout) {
        signal(SIGINT, on_signal);
        signal(SIGTERM, on_signal);
        signal(SIGHUP, on_signal);
    }
    FILE *out = to_stdout ? stdout : open_temporary(outp);
    if (!out) {
        fprintf(stderr, "ssk-decode: cannot write %s: %s\n", outp, strerror(errno));
        ssk_close(a);
        free(tmp_path);
        return 74;
    }
    int status = write_frames(a, in, outp, out, first, stop, skin_only, (uint32_t)group);
    ssk_close(a);
    if (to_stdout) {
        if (fflush(out) != 0 && status == 0) {
            fprintf(stderr, "ssk-decode: cannot write to standard output: %s\n", strerror(errno));
            status = 74;
        }
        return status;
    }
    if (fclose(out) != 0 && status == 0) {
        fprintf(stderr, "ssk-decode: cannot write %s: %s\n", outp, strerror(errno));
        status = 74;
    }
    if (status == 0 && rename(tmp_path, outp) != 0) {
        fprintf(stderr, "ssk-decode: cannot write %s: %s\n", outp, strerror(errno));
        status = 74;
    }
    if (status != 0) unlink(tmp_path);    /* an existing OUT is left as it was */
    tmp_live = 0;
    free(tmp_path);
    return status;
}
