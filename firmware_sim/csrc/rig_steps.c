/* See rig_steps.h. The arithmetic is Capstan's (firmware_sim/rig_friction.py), element by element
 * in the order NumPy evaluates its expressions, so the plant runs bit for bit as it did in Python
 * (built without floating-point contraction: -ffp-contract=off). */
#include "rig_steps.h"

#include <math.h>

#include "board_bank.h"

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

void rig_capstan_tensions(const rig_capstan *c, double *Tn, double *Td)
{
    size_t n = c->n;
    const double *ell = c->ten_length;
    for (size_t i = 0; i < n; ++i) {
        double rb = c->rest_below[i] - c->slid[i], ra = c->rest_above[i] + c->slid[i];
        double k = c->intact[i] * c->EA_N;
        if (Tn)
            Tn[i] = k / rb * max0(ell[i] - rb);
        if (Td)
            Td[i] = k / ra * max0(ell[n + i] - ra);
    }
}

double rig_capstan_peak(const rig_capstan *c, double *peak)
{
    size_t n = c->n;
    const double *ell = c->ten_length;
    double top = 0.0;
    for (size_t i = 0; i < n; ++i) {
        double rb = c->rest_below[i] - c->slid[i], ra = c->rest_above[i] + c->slid[i];
        double k = c->intact[i] * c->EA_N;
        double Tn = k / rb * max0(ell[i] - rb), Td = k / ra * max0(ell[n + i] - ra);
        double T = (Tn >= Td || Tn != Tn) ? Tn : Td;   /* np.maximum: NaN wins */
        peak[i] = T;
        if (i == 0 || (top == top && (T > top || T != T)))   /* np.max: NaN wins */
            top = T;
    }
    return top;
}

void rig_nut_levels(const rig_nut *f, const rig_capstan *c)
{
    size_t n = f->n;
    const double *ell = c->ten_length;
    for (size_t i = 0; i < n; ++i) {
        double rb = c->rest_below[i] - c->slid[i];
        double Tn = c->intact[i] * c->EA_N / rb * max0(ell[i] - rb);
        double slide = f->f0_N + f->thread_per_N * Tn;
        f->sliding[i] = slide;
        f->breakaway[i] = f->ratio * slide;
    }
}

int rig_nut_stick_or_slip(const rig_nut *f)
{
    int changed = 0;
    for (size_t i = 0; i < f->n; ++i) {
        int64_t dof = f->dof[i];
        double level = f->stribeck ? f->sliding[i] * f->stribeck[i] : f->sliding[i];
        double breakaway = f->breakaway[i];
        if (f->held[i]) {
            if (fabs(f->qfrc_constraint[dof]) > breakaway) {   /* the force to hold it exceeds breakaway: slip */
                f->held[i] = 0;
                changed = 1;
            }
        } else if (fabs(f->qvel[dof]) < f->v_stick_m_per_s && fabs(f->qfrc_smooth[dof]) < breakaway) {
            f->held[i] = 1;                                     /* stopped, and held: stick */
            f->eq_data[(size_t)f->lock[i] * f->eq_stride] = f->qpos[f->nut_q[i]];
            changed = 1;
        }
        f->frictionloss[dof] = f->held[i] ? 0.0 : level;
    }
    if (changed)
        for (size_t i = 0; i < f->n; ++i)
            f->eq_active[f->lock[i]] = f->held[i];
    return changed;
}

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

double rig_chunk(const rig_capstan *c, const rig_nut *f, rig_mj_fn step1, rig_mj_fn passive,
                 rig_mj_fn step2, const void *m, void *d, size_t nstep, double *peak)
{
    rig_nut_stick_or_slip(f);
    rig_steps(c, step1, passive, step2, m, d, nstep);
    return rig_capstan_peak(c, peak);
}

void rig_bend_cosines(const double *site_xpos, const int64_t *a, const int64_t *h, const int64_t *b,
                      size_t nbend, double *cos_out)
{
    for (size_t k = 0; k < nbend; ++k) {
        const double *xa = site_xpos + 3 * a[k], *xh = site_xpos + 3 * h[k], *xb = site_xpos + 3 * b[k];
        double u[3], v[3];
        for (int j = 0; j < 3; ++j) {
            u[j] = xh[j] - xa[j];
            v[j] = xb[j] - xh[j];
        }
        double uv = (u[0] * v[0] + u[2] * v[2]) + u[1] * v[1];
        double uu = (u[0] * u[0] + u[2] * u[2]) + u[1] * u[1];
        double vv = (v[0] * v[0] + v[2] * v[2]) + v[1] * v[1];
        double cs = uv / (sqrt(uu * vv) + 1e-12);
        cs = cs >= -1.0 ? cs : -1.0;   /* np.maximum, then np.minimum */
        cos_out[k] = cs <= 1.0 ? cs : 1.0;
    }
}

void rig_load_cells(size_t n, const double *T_N, double inv_fs_per_N, double nl_N, double hy_N,
                    double *hyst_N, const double *noise_N, double *out_N, double code_per_N,
                    double top_code, int64_t *codes)
{
    for (size_t i = 0; i < n; ++i) {
        double T = T_N[i];
        double x = T * inv_fs_per_N;
        x = x >= 0.0 ? x : 0.0;
        x = x <= 1.0 ? x : 1.0;
        double bow = 4.0 * x * (1.0 - x);
        double lo = T - hy_N * bow, hi = T + hy_N * bow, y = hyst_N[i];
        y = y >= lo ? y : lo;
        y = y <= hi ? y : hi;
        hyst_N[i] = y;
        out_N[i] = y + nl_N * bow + noise_N[i];
        if (codes) {
            double q = rint(out_N[i] * code_per_N);
            q = q >= 0.0 ? q : 0.0;
            q = q <= top_code ? q : top_code;
            codes[i] = (int64_t)q;
        }
    }
}

void rig_duty(size_t n, const double *duty, int clip, const unsigned char *on, double volts, double nstep,
              double *ctrl, double *duty_sum)
{
    for (size_t i = 0; i < n; ++i) {
        double d = duty[i];
        if (clip && d == d)   /* np.clip: NaN stays NaN */
            d = d < -1.0 ? -1.0 : (d > 1.0 ? 1.0 : d);
        if (!on[i])
            d = d * 0.0;
        ctrl[i] = d * volts;
        duty_sum[i] += d * nstep;
    }
}

void rig_board_slice_in(const rig_board_slice *s, const double *noise_N, size_t nstep)
{
    const rig_capstan *c = s->capstan;
    rig_capstan_tensions(c, s->cell_at_nut ? s->T_N : NULL, s->cell_at_nut ? NULL : s->T_N);
    rig_load_cells(c->n, s->T_N, s->inv_fs_per_N, s->nl_N, s->hy_N, s->hyst_N, noise_N, s->cell_N,
                   s->code_per_N, s->top_code, s->codes);
    board_bank_step(s->loop, s->board, s->ff_duty_per_N, s->count, s->setpoint_N, s->codes, s->N_per_code,
                    s->duty);
    rig_duty(c->n, s->duty, 1, s->on, s->volts, (double)nstep, s->ctrl, s->duty_sum);
    rig_nut_levels(s->nut, c);
    rig_bend_cosines(s->site_xpos, s->bend_a, s->bend_h, s->bend_b, s->nbend, s->cos_out);
}
