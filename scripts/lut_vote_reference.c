/* A plain AVX2 vote in C, the reference the AVX2 LUT kernel is compared
 * with (issue 18): f32 tables whose rows are stored twice (so a row
 * rotated by D is one run of unaligned loads), Φ-outer with a grid row of
 * N = 128 in 16 accumulators (N = 16: the whole grid in 32), no summary.
 * Random table and correspondences, 64 pairs of 50 as in
 * `cargo bench -p lut --bench vote`; prints the median time per pair.
 *
 *   cc -O3 -mavx2 -mfma scripts/lut_vote_reference.c -o /tmp/vote_ref
 *   /tmp/vote_ref
 */
#include <immintrin.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define PAIRS 64
#define COUNT 50
#define REPEATS 400

typedef struct { int a_i, d, z; } corr_t;

static uint64_t state = 6;
static uint32_t next_u32(void) {
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return (uint32_t)(state >> 33);
}

static double now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e9 + t.tv_nsec;
}

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* grid[phi][theta] = sum over c of table[z][(phi - a_i) mod n][(theta + d) mod n] */
static void vote(int n, const float *table, const corr_t *c, int count, float *grid) {
    int vectors = n / 8;
    for (int phi = 0; phi < n; phi++) {
        __m256 acc[16];
        for (int k = 0; k < vectors; k++) acc[k] = _mm256_setzero_ps();
        for (int i = 0; i < count; i++) {
            int r = (phi - c[i].a_i + n) % n;
            const float *row = table + ((size_t)c[i].z * n + r) * 2 * n + c[i].d;
            for (int k = 0; k < vectors; k++)
                acc[k] = _mm256_add_ps(acc[k], _mm256_loadu_ps(row + 8 * k));
        }
        for (int k = 0; k < vectors; k++) _mm256_storeu_ps(grid + phi * n + 8 * k, acc[k]);
    }
}

static void run(int n) {
    size_t cells = (size_t)n * n * 2 * n;
    float *table = aligned_alloc(64, cells * sizeof(float));
    for (size_t i = 0; i < cells / 2; i++) table[i] = (float)(next_u32() % 256);
    /* Each row twice. */
    for (int z = 0; z < n; z++)
        for (int r = 0; r < n; r++)
            for (int e = 0; e < n; e++) {
                float v = (float)(next_u32() % 256);
                table[((size_t)z * n + r) * 2 * n + e] = v;
                table[((size_t)z * n + r) * 2 * n + n + e] = v;
            }
    corr_t *pairs = malloc(sizeof(corr_t) * PAIRS * COUNT);
    for (int i = 0; i < PAIRS * COUNT; i++) {
        pairs[i].a_i = next_u32() % n;
        pairs[i].d = next_u32() % n;
        pairs[i].z = next_u32() % n;
    }
    float *grid = aligned_alloc(64, sizeof(float) * n * n);
    double *times = malloc(sizeof(double) * REPEATS);
    double sink = 0;
    for (int rep = 0; rep < REPEATS; rep++) {
        double start = now_ns();
        for (int p = 0; p < PAIRS; p++) {
            vote(n, table, pairs + p * COUNT, COUNT, grid);
            sink += grid[p % (n * n)];
        }
        times[rep] = (now_ns() - start) / PAIRS;
    }
    qsort(times, REPEATS, sizeof(double), cmp);
    printf("c-reference/vote_n50_b%d median %.3f us per pair (sink %g)\n", n, times[REPEATS / 2] / 1e3,
           sink);
    free(table);
    free(pairs);
    free(grid);
    free(times);
}

int main(void) {
    run(16);
    run(128);
    return 0;
}
