/* What the libFuzzer targets share: a reader over the fuzzer's bytes and the invariant check.
 * Fuzzing only (csrc/Makefile: fuzz, fuzz-smoke); never linked into the core. */
#ifndef CAIC_FUZZ_H
#define CAIC_FUZZ_H

#include <float.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "caic/caic.h"

/* An invariant the core promises: when it does not hold, stop as a crash libFuzzer records. */
#define FZ_REQUIRE(cond)                                                                 \
    do {                                                                                 \
        if (!(cond)) {                                                                   \
            fprintf(stderr, "invariant broken: %s (%s:%d)\n", #cond, __FILE__, __LINE__); \
            abort();                                                                     \
        }                                                                                \
    } while (0)

typedef struct {
    const uint8_t *p;
    size_t n;
} fz;

static inline uint8_t fz_u8(fz *f)
{
    uint8_t v = 0;
    if (f->n > 0u) {
        v = *f->p++;
        f->n--;
    }
    return v;
}

static inline uint16_t fz_u16(fz *f) { return (uint16_t)(fz_u8(f) | (fz_u8(f) << 8)); }

/* A value in [lo, hi] (65536 steps). */
static inline caic_real fz_in(fz *f, double lo, double hi)
{
    return (caic_real)(lo + (hi - lo) * (double)fz_u16(f) / 65535.0);
}

/* Any value: mostly within [lo, hi], else one of the IEEE edges or a raw bit pattern. */
static inline caic_real fz_any(fz *f, double lo, double hi)
{
    const uint8_t sel = fz_u8(f);
    double raw;
    uint8_t b[8];
    size_t i;
    switch (sel & 15u) {
    case 0: return (caic_real)NAN;
    case 1: return (caic_real)INFINITY;
    case 2: return -(caic_real)INFINITY;
    case 3: return (caic_real)0.0;
    case 4: return (caic_real)-0.0;
    case 5: return (caic_real)(sel & 16u ? DBL_MAX : -DBL_MAX);
    case 6: return (caic_real)(sel & 16u ? DBL_MIN / 4.0 : -DBL_MIN / 4.0); /* subnormal */
    case 7:
        for (i = 0; i < 8u; ++i) b[i] = fz_u8(f);
        memcpy(&raw, b, sizeof raw);
        return (caic_real)raw;
    default: return fz_in(f, lo, hi);
    }
}

static inline int fz_finite_all(const caic_real *v, size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i) {
        if (!isfinite(v[i])) return 0;
    }
    return 1;
}

#endif
