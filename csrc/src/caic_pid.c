/* The force PID; see caic_pid.h for the discrete form and the anti-windup rule. */
#include "caic/caic_pid.h"

static int nonneg_finite(caic_real v) { return CAIC_FINITE(v) && v >= CAIC_R(0.0); }

caic_status caic_pid_check(const caic_pid_cfg *cfg)
{
    if (cfg == NULL) {
        return CAIC_ERR_NULL;
    }
    if (!nonneg_finite(cfg->kp)) {
        return CAIC_ERR_PID_KP;
    }
    if (!nonneg_finite(cfg->ki)) {
        return CAIC_ERR_PID_KI;
    }
    if (!nonneg_finite(cfg->kd)) {
        return CAIC_ERR_PID_KD;
    }
    if (!nonneg_finite(cfg->tau_d_s)) {
        return CAIC_ERR_PID_TAU_D;
    }
    if (!CAIC_FINITE(cfg->out_min)) {
        return CAIC_ERR_PID_OUT_MIN;
    }
    if (!(CAIC_FINITE(cfg->out_max) && cfg->out_max > cfg->out_min)) {
        return CAIC_ERR_PID_OUT_MAX;
    }
    if (!(CAIC_FINITE(cfg->dt_s) && cfg->dt_s > CAIC_R(0.0))) {
        return CAIC_ERR_DT;
    }
    return CAIC_OK;
}

caic_status caic_pid_init(caic_pid *s, const caic_pid_cfg *cfg, size_t n, caic_pid_slot *buf)
{
    caic_status st;
    if (s == NULL || buf == NULL) {
        return CAIC_ERR_NULL;
    }
    st = caic_pid_check(cfg);
    if (st != CAIC_OK) {
        return st;
    }
    if (n == 0u) {
        return CAIC_ERR_COUNT;
    }
    s->cfg = *cfg;
    s->n = n;
    s->buf = buf;
    s->cur = 0u;
    s->ki_dt = cfg->ki * cfg->dt_s;
    s->d_a = cfg->tau_d_s / (cfg->tau_d_s + cfg->dt_s);
    s->d_b = cfg->kd / (cfg->tau_d_s + cfg->dt_s);
    caic_pid_reset(s);
    return CAIC_OK;
}

void caic_pid_reset(caic_pid *s)
{
    size_t i;
    caic_pid_slot *cur;
    if (s == NULL) {
        return;
    }
    cur = s->buf + (size_t)s->cur * s->n;
    for (i = 0; i < s->n; ++i) {
        cur[i].i_term = CAIC_R(0.0);
        cur[i].d_term = CAIC_R(0.0);
        cur[i].y_prev = CAIC_R(0.0);
        cur[i].out = CAIC_R(0.0);
    }
    s->primed = 0u;
}

static void hold_outputs(const caic_pid *s, caic_real *out)
{
    size_t i;
    const caic_pid_slot *cur = s->buf + (size_t)s->cur * s->n;
    for (i = 0; i < s->n; ++i) {
        out[i] = cur[i].out;
    }
}

caic_status caic_pid_step(caic_pid *s, const caic_real *setpoint, const caic_real *measured,
                          const uint8_t *saturated, caic_real *out)
{
    return caic_pid_step_ff(s, setpoint, measured, NULL, saturated, out);
}

caic_status caic_pid_step_ff(caic_pid *s, const caic_real *setpoint, const caic_real *measured,
                             const caic_real *ff, const uint8_t *saturated, caic_real *out)
{
    const caic_pid_slot *a;
    caic_pid_slot *b;
    caic_real kp, ki_dt, d_a, d_b, out_max, out_min;   /* read once: a store to out or b may alias them */
    size_t i, n;
    int bad = 0, primed;
    if (s == NULL || setpoint == NULL || measured == NULL || out == NULL) {
        return CAIC_ERR_NULL;
    }
    for (i = 0; i < s->n; ++i) {
        if (!CAIC_FINITE(setpoint[i]) || !CAIC_FINITE(measured[i]) ||
            (ff != NULL && !CAIC_FINITE(ff[i]))) {
            hold_outputs(s, out);
            return CAIC_ERR_NONFINITE;
        }
    }
    a = s->buf + (size_t)s->cur * s->n;
    b = s->buf + (size_t)(s->cur ^ 1u) * s->n;
    kp = s->cfg.kp;
    ki_dt = s->ki_dt;
    d_a = s->d_a;
    d_b = s->d_b;
    out_max = s->cfg.out_max;
    out_min = s->cfg.out_min;
    primed = s->primed != 0u;
    n = s->n;
    for (i = 0; i < n; ++i) {
        const caic_real y = measured[i];
        const caic_real e = setpoint[i] - y;
        const caic_real p = kp * e;
        const caic_real d = primed ? d_a * a[i].d_term - d_b * (y - a[i].y_prev) : CAIC_R(0.0);
        const caic_real inc = ki_dt * e;
        const caic_real f = ff != NULL ? ff[i] : CAIC_R(0.0); /* inside the limits: anti-windup sees it */
        caic_real i_term = a[i].i_term + inc;
        caic_real v = p + i_term + d + f;
        if (v > out_max && inc > CAIC_R(0.0)) {
            /* grow only until the output reaches the limit, never beyond where it was */
            const caic_real room = out_max - p - d - f;
            i_term = room > a[i].i_term ? room : a[i].i_term;
        } else if (v < out_min && inc < CAIC_R(0.0)) {
            const caic_real room = out_min - p - d - f;
            i_term = room < a[i].i_term ? room : a[i].i_term;
        } else if (saturated != NULL && saturated[i] != 0u
                   && (v >= CAIC_R(0.0) ? inc > CAIC_R(0.0) : inc < CAIC_R(0.0))) {
            i_term = a[i].i_term; /* saturated downstream in the direction of the output */
        }
        v = p + i_term + d + f;
        if (v > out_max) {
            v = out_max;
        } else if (v < out_min) {
            v = out_min;
        }
        bad |= !CAIC_FINITE(i_term) || !CAIC_FINITE(d) || !CAIC_FINITE(v);
        b[i].i_term = i_term;
        b[i].d_term = d;
        b[i].y_prev = y;
        b[i].out = v;
        out[i] = v;
    }
    if (bad) {
        hold_outputs(s, out);
        return CAIC_ERR_OVERFLOW;
    }
    s->cur ^= 1u;
    s->primed = 1u;
    return CAIC_OK;
}

caic_status caic_pid_integrators(const caic_pid *s, caic_real *i_term)
{
    const caic_pid_slot *cur;
    size_t i;
    if (s == NULL || i_term == NULL) {
        return CAIC_ERR_NULL;
    }
    cur = s->buf + (size_t)s->cur * s->n;
    for (i = 0; i < s->n; ++i) {
        i_term[i] = cur[i].i_term;
    }
    return CAIC_OK;
}
