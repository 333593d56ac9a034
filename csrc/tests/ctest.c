#ifdef CTEST_TRAP_FP
#define _GNU_SOURCE /* feenableexcept: glibc */
#include <fenv.h>
#define CTEST_TRAPS (FE_INVALID | FE_DIVBYZERO | FE_OVERFLOW)
#endif
#include "ctest.h"

const char *ctest_current = "(none)";

void ctest_run(const char *suite, const ctest_case *cases, int count, int *passed, int *failed)
{
    int i;
    for (i = 0; i < count; ++i) {
        ctest t = {0};
        ctest_current = cases[i].name;
#ifdef CTEST_TRAP_FP
        feclearexcept(FE_ALL_EXCEPT);
        feenableexcept(CTEST_TRAPS);   /* again for each test: one may have let them through */
#endif
        cases[i].fn(&t);
        if (t.failures == 0) {
            (*passed)++;
            printf("ok   %s.%s\n", suite, cases[i].name);
        } else {
            (*failed)++;
            printf("FAIL %s.%s\n", suite, cases[i].name);
        }
    }
}

void ctest_fp_expected(void)
{
#ifdef CTEST_TRAP_FP
    fedisableexcept(CTEST_TRAPS);
#endif
}
