/* Feeds decoded RGB-D frames to the svseg C ABI and exports the labelled surface.
 *
 * Usage: fuse_7scenes FRAMES_DIR OUT_FILE [THREADS]
 *
 * FRAMES_DIR holds what `core/ffi/tests/c_example.rs` decodes from 7-Scenes (C has no PNG
 * decoder here): `stream.txt` ("width height fx fy cx cy depth_unit_m frames voxel_size_m
 * max_blocks keyframe_every"), and per frame i (6 digits) `i.depth` (u16 per pixel), `i.rgb`
 * (3 bytes per pixel), `i.labels` and `i.conf` (a byte per pixel: 2D class ids and their
 * confidences), `i.pose` (16 doubles, row-major camera-to-world), all little-endian.
 * The engine runs mode psf; OUT_FILE gets the point count (u64), then xyz (f32), rgb and
 * label bytes of every surface point.
 *
 * Build: cc -std=c11 -Wall -Wextra -Werror -I core/ffi/include core/ffi/examples/c/fuse_7scenes.c \
 *          target/debug/libsvseg_ffi.a -lpthread -ldl -lm -o fuse_7scenes
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include "svseg.h"

/* Reads exactly `len` bytes of `dir/index.ext` into `out`; 0 on success. */
static int read_raw(const char *dir, unsigned index, const char *ext, void *out, size_t len) {
    char path[4096];
    snprintf(path, sizeof path, "%s/%06u.%s", dir, index, ext);
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        fprintf(stderr, "cannot open %s\n", path);
        return 1;
    }
    size_t got = fread(out, 1, len, f);
    fclose(f);
    if (got != len) {
        fprintf(stderr, "%s: %zu bytes, expected %zu\n", path, got, len);
        return 1;
    }
    return 0;
}

/* Prints the status's message and returns 1 when it is not SVSEG_OK. */
static int failed(const char *what, SvsegStatus status) {
    if (status == SVSEG_OK) {
        return 0;
    }
    fprintf(stderr, "%s: %s (%d)\n", what, svseg_error_message(status), (int)status);
    return 1;
}

int main(int argc, char **argv) {
    if (argc < 3) {
        fprintf(stderr, "usage: %s FRAMES_DIR OUT_FILE [THREADS]\n", argv[0]);
        return 2;
    }
    const char *dir = argv[1];
    char path[4096];
    snprintf(path, sizeof path, "%s/stream.txt", dir);
    FILE *meta = fopen(path, "r");
    if (meta == NULL) {
        fprintf(stderr, "cannot open %s\n", path);
        return 1;
    }
    SvsegIntrinsics k;
    float depth_unit_m, voxel_size_m;
    unsigned frames, max_blocks, keyframe_every;
    int fields = fscanf(meta, "%u %u %f %f %f %f %f %u %f %u %u", &k.width, &k.height, &k.fx,
                        &k.fy, &k.cx, &k.cy, &depth_unit_m, &frames, &voxel_size_m,
                        &max_blocks, &keyframe_every);
    fclose(meta);
    if (fields != 11) {
        fprintf(stderr, "%s: expected 11 numbers\n", path);
        return 1;
    }

    SvsegConfig config;
    if (failed("config", svseg_config_default(&config))) {
        return 1;
    }
    config.mode = SVSEG_MODE_PSF;
    config.voxel_size_m = voxel_size_m;
    config.max_blocks = max_blocks;
    config.keyframe_every = keyframe_every;
    config.threads = argc > 3 ? (uint32_t)atoi(argv[3]) : 0;
    SvsegEngine *engine = NULL;
    if (failed("create", svseg_engine_create(&config, NULL, 0, &engine))) {
        return 1;
    }

    size_t pixels = (size_t)k.width * k.height;
    uint16_t *depth = malloc(pixels * sizeof *depth);
    uint8_t *rgb = malloc(3 * pixels);
    uint8_t *labels = malloc(pixels);
    uint8_t *conf = malloc(pixels);
    int status = 1;
    if (depth == NULL || rgb == NULL || labels == NULL || conf == NULL) {
        fprintf(stderr, "out of memory\n");
        goto done;
    }
    SvsegFrame frame = {
        .intrinsics = k,
        .colour_rgb = rgb,
        .colour_len = 3 * pixels,
        .labels = labels,
        .labels_len = pixels,
        .confidence = conf,
        .confidence_len = pixels,
    };
    for (unsigned i = 0; i < frames; ++i) {
        if (read_raw(dir, i, "depth", depth, pixels * sizeof *depth) ||
            read_raw(dir, i, "rgb", rgb, 3 * pixels) || read_raw(dir, i, "labels", labels, pixels) ||
            read_raw(dir, i, "conf", conf, pixels) ||
            read_raw(dir, i, "pose", frame.T_W_C, sizeof frame.T_W_C)) {
            goto done;
        }
        SvsegFrameReport report;
        if (failed("process",
                   svseg_engine_process(engine, depth, pixels, depth_unit_m, &frame, &report))) {
            goto done;
        }
        printf("frame %llu: %u blocks, %u supervoxels, %llu us\n",
               (unsigned long long)report.frame, report.map_blocks, report.supervoxels,
               (unsigned long long)report.total_us);
    }

    size_t count = 0, written = 0;
    if (failed("surface count", svseg_surface_count(engine, &count))) {
        goto done;
    }
    float *points = malloc(3 * count * sizeof *points + 1);
    uint8_t *colours = malloc(3 * count + 1);
    uint8_t *point_labels = malloc(count + 1);
    if (points != NULL && colours != NULL && point_labels != NULL &&
        !failed("surface export", svseg_surface_export(engine, points, colours, point_labels,
                                                       count, &written))) {
        FILE *out = fopen(argv[2], "wb");
        uint64_t n = written;
        if (out != NULL && fwrite(&n, sizeof n, 1, out) == 1 &&
            fwrite(points, sizeof *points, 3 * written, out) == 3 * written &&
            fwrite(colours, 1, 3 * written, out) == 3 * written &&
            fwrite(point_labels, 1, written, out) == written) {
            uint8_t first = 0;
            if (written > 0) {
                svseg_label_at(engine, points[0], points[1], points[2], &first);
            }
            printf("surface: %zu points (first labelled %u) -> %s\n", written, first, argv[2]);
            status = 0;
        } else {
            fprintf(stderr, "cannot write %s\n", argv[2]);
        }
        if (out != NULL && fclose(out) != 0) {
            status = 1;
        }
    }
    free(points);
    free(colours);
    free(point_labels);
done:
    free(depth);
    free(rgb);
    free(labels);
    free(conf);
    svseg_engine_destroy(engine);
    return status;
}
