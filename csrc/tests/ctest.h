/* A minimal test harness: each test takes a ctest*, checks count failures, main prints
 * "N passed, N failed" and exits non-zero on any failure. Tests only; never linked into the core. */
#ifndef CTEST_H
#define CTEST_H

#include <stdio.h>

#include "caic/caic_types.h"

typedef struct {
    int failures; /* checks failed in the current test */
} ctest;

typedef void (*ctest_fn)(ctest *t);

typedef struct {
    const char *name;
    ctest_fn fn;
} ctest_case;

#ifdef CAIC_REAL_FLOAT
#define CTEST_RTOL 2e-4
#define CTEST_HUGE 3e38f   /* finite, and a few times it is not */
#else
#define CTEST_RTOL 1e-10
#define CTEST_HUGE 1e308
#endif

#define CHECK(t, cond)                                                        \
    do {                                                                      \
        if (!(cond)) {                                                        \
            printf("  %s:%d: CHECK(%s) failed\n", __FILE__, __LINE__, #cond); \
            (t)->failures++;                                                  \
        }                                                                     \
    } while (0)

/* |a - b| <= rtol*max(|a|, |b|, scale): scale is the magnitude the comparison is relative to */
#define CHECK_CLOSE(t, a, b, rtol, scale)                                                \
    do {                                                                                 \
        double ca_ = (double)(a), cb_ = (double)(b), cs_ = (double)(scale);              \
        double cm_ = ca_ < 0 ? -ca_ : ca_;                                               \
        double cn_ = cb_ < 0 ? -cb_ : cb_;                                               \
        double cd_ = ca_ - cb_;                                                          \
        if (cn_ > cm_) cm_ = cn_;                                                        \
        if (cs_ > cm_) cm_ = cs_;                                                        \
        if (cd_ < 0) cd_ = -cd_;                                                         \
        if (!(cd_ <= (double)(rtol) * cm_)) {                                            \
            printf("  %s:%d: %s = %.17g, %s = %.17g (tolerance %.3g)\n", __FILE__, __LINE__, \
                   #a, ca_, #b, cb_, (double)(rtol) * cm_);                              \
            (t)->failures++;                                                             \
        }                                                                                \
    } while (0)

/* the test now running (named by the floating-point trap's handler) */
extern const char *ctest_current;

/* The current test provokes a floating-point exception on purpose (an overflow it checks is
 * rejected): the trapping build lets it through until the test ends. */
void ctest_fp_expected(void);

void ctest_run(const char *suite, const ctest_case *cases, int count, int *passed, int *failed);

#endif
