/* See rig_steps.h. The arithmetic is Capstan's (firmware_sim/rig_friction.py), element by element
 * in the order NumPy evaluates its expressions, so the plant runs bit for bit as it did in Python
 * (built without floating-point contraction: -ffp-contract=off). */
#include "rig_steps.h"

void rig_capstan_apply(const rig_capstan *c)
{
    size_t n = c->n;
    for (size_t i = 0; i < n; ++i) {
        double rb = c->rest_below[i] - c->slid[i];
        double ra = c->rest_above[i] + c->slid[i];
        double k = c->intact[i] * c->EA_N;
        c->lengthspring[2 * i + 1] = rb;
        c->lengthspring[2 * (n + i) + 1] = ra;
        c->stiffness[i] = k / rb;
        c->stiffness[n + i] = k / ra;
    }
}

static double max0(double x) { return x >= 0.0 ? x : 0.0; }

int rig_capstan_slide(const rig_capstan *c)
{
    size_t n = c->n;
    const double *ell = c->ten_length;
    int any = 0;
    for (size_t i = 0; i < n; ++i) {
        double rb = c->rest_below[i] - c->slid[i], ra = c->rest_above[i] + c->slid[i];
        double kb = c->EA_N / rb, ka = c->EA_N / ra;
        double b = ell[i] - rb, a = ell[n + i] - ra;        /* each side's stretch */
        double Tb = kb * max0(b), Ta = ka * max0(a), F = c->factor[i];
        if (Ta > F * Tb || Tb > F * Ta)
            any = 1;
    }
    if (!any)
        return 0;
    for (size_t i = 0; i < n; ++i) {
        double rb = c->rest_below[i] - c->slid[i], ra = c->rest_above[i] + c->slid[i];
        double kb = c->EA_N / rb, ka = c->EA_N / ra;
        double b = ell[i] - rb, a = ell[n + i] - ra;
        double Tb = kb * max0(b), Ta = ka * max0(a), F = c->factor[i];
        double ds = 0.0;
        if (Ta > F * Tb)                                   /* the disc's side pulls the wire through */
            ds = (ka * a - F * kb * b) / (ka + F * kb);
        else if (Tb > F * Ta)                              /* the nut's side does */
            ds = (F * ka * a - kb * b) / (kb + F * ka);
        if (a + b <= 0.0) {                                /* the whole wire is slack */
            double up = 0.0 >= a ? 0.0 : a;
            ds = up <= -b ? up : -b;
        }
        c->slid[i] += ds * (c->intact[i] > 0.0 ? 1.0 : 0.0);
    }
    rig_capstan_apply(c);
    return 1;
}

size_t rig_steps(const rig_capstan *c, rig_mj_fn step1, rig_mj_fn passive, rig_mj_fn step2,
                 const void *m, void *d, size_t nstep)
{
    size_t slid = 0;
    for (size_t k = 0; k < nstep; ++k) {
        step1(m, d);
        if (rig_capstan_slide(c)) {
            passive(m, d);   /* the springs' forces on the new rest lengths */
            ++slid;
        }
        step2(m, d);
    }
    return slid;
}
