#include "ctest.h"

void ctest_run(const char *suite, const ctest_case *cases, int count, int *passed, int *failed)
{
    int i;
    for (i = 0; i < count; ++i) {
        ctest t = {0};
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
