/* Runs every C unit test of the core; prints "N passed, N failed" and exits non-zero on failure.
 * The same file runs natively and on the emulated Cortex-M4F (output through semihosting). */
#include <stdio.h>

#include "tests.h"

int main(void)
{
    int passed = 0, failed = 0;
    printf("caic core tests, caic_real is %s\n",
           sizeof(caic_real) == sizeof(float) ? "float" : "double");
    ctest_run("aic", aic_cases, aic_case_count, &passed, &failed);
    ctest_run("pid", pid_cases, pid_case_count, &passed, &failed);
    ctest_run("kin", kin_cases, kin_case_count, &passed, &failed);
    ctest_run("coord", coord_cases, coord_case_count, &passed, &failed);
    ctest_run("frame", frame_cases, frame_case_count, &passed, &failed);
    ctest_run("sup", sup_cases, sup_case_count, &passed, &failed);
    printf("%d passed, %d failed\n", passed, failed);
    return failed == 0 ? 0 : 1;
}
