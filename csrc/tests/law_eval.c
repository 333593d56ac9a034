/* Evaluates the law for the Python agreement tests, in whichever caic_real this is built with.
 * stdin: "k Kbar Dbar gamma1 gamma2 dt n", then n lines "x1 x2 w11 w12 w13 w2".
 * stdout: n lines "u wdot1 wdot2 wdot3 wdot4"; exit 1 on bad input or a non-OK status. */
#include <stdio.h>

#include "caic/caic_aic.h"

#define NMAX 256

int main(void)
{
    double k, kb, db, g1, g2, dt;
    int n, i, j;
    static caic_aic_slot buf[2 * NMAX];
    static caic_real x1[NMAX], x2[NMAX], w[4 * NMAX], u[NMAX], wd[4 * NMAX];
    caic_aic_cfg c;
    caic_aic s;
    if (scanf("%lf %lf %lf %lf %lf %lf %d", &k, &kb, &db, &g1, &g2, &dt, &n) != 7 || n < 1 || n > NMAX) {
        return 1;
    }
    c.k = (caic_real)k;
    c.Kbar = (caic_real)kb;
    c.Dbar = (caic_real)db;
    c.gamma1 = (caic_real)g1;
    c.gamma2 = (caic_real)g2;
    c.dt_s = (caic_real)dt;
    for (i = 0; i < n; ++i) {
        double v[6];
        if (scanf("%lf %lf %lf %lf %lf %lf", &v[0], &v[1], &v[2], &v[3], &v[4], &v[5]) != 6) {
            return 1;
        }
        x1[i] = (caic_real)v[0];
        x2[i] = (caic_real)v[1];
        for (j = 0; j < 4; ++j) w[4 * i + j] = (caic_real)v[2 + j];
    }
    if (caic_aic_init(&s, &c, (size_t)n, buf, w) != CAIC_OK ||
        caic_aic_law(&s, x1, x2, u, wd) != CAIC_OK) {
        return 1;
    }
    for (i = 0; i < n; ++i) {
        printf("%.17g %.17g %.17g %.17g %.17g\n", (double)u[i], (double)wd[4 * i],
               (double)wd[4 * i + 1], (double)wd[4 * i + 2], (double)wd[4 * i + 3]);
    }
    return 0;
}
