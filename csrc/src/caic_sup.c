/* The supervisor; see caic_sup.h for the checks, the reactions and the state machine. */
#include "caic/caic_sup.h"

#include <string.h>

static int finite_pos(caic_real v) { return CAIC_FINITE(v) && v > CAIC_R(0.0); }
static int finite_nonneg(caic_real v) { return CAIC_FINITE(v) && v >= CAIC_R(0.0); }
/* |v| for the checks' comparisons (one VABS on the M4F, where v < 0 ? -v : v is a compare and a
   branch): the two differ only in the sign of a zero, which no comparison sees */
static caic_real absr(caic_real v) { return CAIC_FABS(v); }

size_t caic_sup_row_len(size_t m) { return 3u + 8u * m; }

caic_status caic_sup_check(const caic_sup_cfg *cfg, size_t m)
{
    size_t i;
    if (cfg == NULL) return CAIC_ERR_NULL;
    if (m == 0u || m > CAIC_SUP_MAX) return CAIC_ERR_COUNT;
    for (i = 0; i < CAIC_SUP_N_CHECKS; ++i) {
        if (cfg->rule[i].reaction > CAIC_SUP_OFF) return CAIC_ERR_SUP_RULE;
    }
    if (!finite_nonneg(cfg->tension_noise_N)) return CAIC_ERR_SUP_TENSION_NOISE;
    if (!finite_pos(cfg->tension_range_N)) return CAIC_ERR_SUP_TENSION_RANGE;
    if (!finite_pos(cfg->tension_step_N)) return CAIC_ERR_SUP_TENSION_STEP;
    if (!finite_pos(cfg->length_step_m)) return CAIC_ERR_SUP_LENGTH_STEP;
    if (!finite_nonneg(cfg->stuck_band_N) || !finite_nonneg(cfg->stuck_length_m)) return CAIC_ERR_SUP_STUCK_BAND;
    if (!finite_pos(cfg->stuck_cmd)) return CAIC_ERR_SUP_STUCK_CMD;
    if (!CAIC_FINITE(cfg->slack_N)) return CAIC_ERR_SUP_SLACK;
    if (!finite_pos(cfg->joint_max_rad)) return CAIC_ERR_SUP_JOINT_MAX;
    if (!finite_pos(cfg->w_max)) return CAIC_ERR_SUP_W_MAX;
    if (!finite_nonneg(cfg->hold_ramp_s)) return CAIC_ERR_SUP_HOLD_RAMP;
    if (!finite_pos(cfg->following_max) || !finite_nonneg(cfg->stall_cmd) || !finite_nonneg(cfg->stall_length_m)
        || !finite_nonneg(cfg->stall_speed_m_s) || (cfg->stall_cmd > CAIC_R(0.0) && !(cfg->stall_speed_m_s > CAIC_R(0.0)))) {
        return CAIC_ERR_SUP_FOLLOWING;
    }
    if (!finite_pos(cfg->length_fit_m)) return CAIC_ERR_SUP_LENGTH_FIT;
    if (!finite_pos(cfg->statics_max_Nm) || !finite_nonneg(cfg->statics_filter_s)) return CAIC_ERR_SUP_STATICS;
    if (!finite_pos(cfg->dt_s)) return CAIC_ERR_DT;
    for (i = 0; i < m; ++i) {
        if (!CAIC_FINITE(cfg->T_max_N[i]) || !(cfg->T_max_N[i] > cfg->slack_N)) return CAIC_ERR_SUP_T_MAX;
    }
    return CAIC_OK;
}

caic_status caic_sup_init(caic_sup *s, const caic_sup_cfg *cfg, size_t m, size_t n_joints,
                          const caic_real *preload_N, caic_real *bb, size_t bb_rows)
{
    caic_status st;
    size_t i;
    if (s == NULL || preload_N == NULL || (bb == NULL && bb_rows != 0u)) return CAIC_ERR_NULL;
    st = caic_sup_check(cfg, m);
    if (st != CAIC_OK) return st;
    if (n_joints > CAIC_SUP_MAX_JOINTS) return CAIC_ERR_SUP_JOINTS;
    for (i = 0; i < m; ++i) {
        if (!CAIC_FINITE(preload_N[i])) return CAIC_ERR_SUP_PRELOAD;
    }
    memset(s, 0, sizeof *s);
    s->cfg = *cfg;
    s->m = m;
    s->n_joints = n_joints;
    for (i = 0; i < m; ++i) s->preload_N[i] = preload_N[i];
    s->state = CAIC_SUP_RUN;
    s->first_check = -1;
    s->first_index = -1;
    s->cause_check = -1;
    s->cause_index = -1;
    s->bb = bb;
    s->bb_rows = bb_rows;
    return CAIC_OK;
}

caic_status caic_sup_configure(caic_sup *s, const caic_sup_cfg *cfg)
{
    caic_status st;
    if (s == NULL) return CAIC_ERR_NULL;
    st = caic_sup_check(cfg, s->m);
    if (st != CAIC_OK) return st;
    s->pending = *cfg;
    s->has_pending = 1u;
    return CAIC_OK;
}

/* Each check's raw condition for actuator (or joint) i this cycle, from in and the last slot;
   the slot the step would commit into next (NULL: only the conditions). */
typedef struct {
    uint8_t hit[CAIC_SUP_N_CHECKS][CAIC_SUP_MAX];
} conditions;

static void evaluate(const caic_sup *s, const caic_sup_in *in, const caic_sup_slot *last,
                     caic_sup_slot *next, conditions *c)
{
    const caic_sup_cfg *cfg = &s->cfg;
    /* the bounds and the inputs' pointers read once: a condition is a byte, and a byte store may
       alias anything, so read in the loop they would be read again after every condition */
    const caic_real noise = cfg->tension_noise_N, range = cfg->tension_range_N, slack = cfg->slack_N;
    const caic_real t_step = cfg->tension_step_N, l_step = cfg->length_step_m, band = cfg->stuck_band_N;
    const caic_real stuck_cmd = cfg->stuck_cmd, stuck_l = cfg->stuck_length_m, w_max = cfg->w_max;
    const caic_real fol_max = cfg->following_max, stall_cmd = cfg->stall_cmd, stall_l = cfg->stall_length_m;
    const caic_real fit_max = cfg->length_fit_m;
    const caic_real *const T_N = in->T_N, *const l_m = in->l_m, *const cmd = in->cmd, *const w_in = in->w;
    const caic_real *const fe = in->following_e, *const fr = in->fit_r;
    const uint16_t *const flags = in->flags;
    const int primed = last->primed != 0u;
    const size_t m = s->m;
    caic_real ref_T, ref_cmd, ref_l;
    size_t i, k;
    memset(c, 0, sizeof *c);
    for (i = 0; i < m; ++i) {
        const caic_real T = T_N[i], l = l_m[i];
        const int ok = CAIC_FINITE(T) && CAIC_FINITE(l);
        c->hit[CAIC_SUP_SENSOR_NONFINITE][i] = (uint8_t)!ok;
        if (ok) {
            c->hit[CAIC_SUP_TENSION_RANGE][i] = (uint8_t)(T < -noise || T >= range);
            c->hit[CAIC_SUP_SLACK][i] = (uint8_t)(T < slack);
            c->hit[CAIC_SUP_OVER_TENSION][i] = (uint8_t)(T > cfg->T_max_N[i]);
            if (primed) {
                c->hit[CAIC_SUP_TENSION_STEP][i] = (uint8_t)(absr(T - last->T_prev[i]) > t_step);
                c->hit[CAIC_SUP_LENGTH_STEP][i] = (uint8_t)(absr(l - last->l_prev[i]) > l_step);
            }
        }
        /* STUCK: the references move with the tension; while the command has moved by more than
           stuck_cmd since they were set, or the length by more than stuck_length_m (if > 0), and
           the tension has not left its band, it counts. Without a command the length alone */
        ref_T = last->T_ref[i];
        ref_cmd = last->cmd_ref[i];
        ref_l = last->l_ref[i];
        if (ok) {
            const int has_cmd = cmd != NULL && CAIC_FINITE(cmd[i]);
            if (!primed || absr(T - last->T_ref[i]) > band) {
                ref_T = T;
                ref_cmd = has_cmd ? cmd[i] : last->cmd_ref[i];
                ref_l = l;
            } else if ((has_cmd && absr(cmd[i] - last->cmd_ref[i]) > stuck_cmd)
                       || (stuck_l > CAIC_R(0.0) && absr(l - last->l_ref[i]) > stuck_l)) {
                c->hit[CAIC_SUP_STUCK][i] = 1u;
            }
        }
        if (next != NULL) {
            next->T_prev[i] = ok ? T : last->T_prev[i];
            next->l_prev[i] = ok ? l : last->l_prev[i];
            next->T_ref[i] = ref_T;
            next->cmd_ref[i] = ref_cmd;
            next->l_ref[i] = ref_l;
        }
        if (cmd != NULL) {
            int bad = !CAIC_FINITE(cmd[i]);
            if (w_in != NULL) {
                for (k = 0; k < 4u; ++k) {
                    const caic_real w = w_in[4u * i + k];
                    if (!CAIC_FINITE(w)) bad = 1;
                    else if (absr(w) > w_max) c->hit[CAIC_SUP_ESTIMATES][i] = 1u;
                }
            }
            c->hit[CAIC_SUP_CTRL_NONFINITE][i] = (uint8_t)bad;
        }
        if (fe != NULL) {   /* a non-finite error is its inputs' fault: not this check's */
            const caic_real e = fe[i];
            c->hit[CAIC_SUP_FOLLOWING][i] = (uint8_t)(CAIC_FINITE(e) && absr(e) > fol_max);
        }
        /* FOLLOWING, the drive's own side: the command its motion does not explain, |cmd| less the
           step the way the command drives (a positive one winds in: l falls; a step within
           stall_length_m is none; any step is against a zero command) over the cycle's unloaded step
           at a command of 1, at least stall_cmd. Compared without a division: the step at most
           (|cmd| - stall_cmd) v dt */
        if (stall_cmd > CAIC_R(0.0) && cmd != NULL && CAIC_FINITE(cmd[i]) && ok && primed) {
            const caic_real u = cmd[i];
            caic_real step = last->l_prev[i] - l;
            if (absr(step) <= stall_l) step = CAIC_R(0.0);
            if (u < CAIC_R(0.0)) step = -step;
            else if (!(u > CAIC_R(0.0))) step = -absr(step);   /* a zero command asks for no way at all */
            if (step <= (absr(u) - stall_cmd) * cfg->stall_speed_m_s * cfg->dt_s) {
                c->hit[CAIC_SUP_FOLLOWING][i] = 1u;
            }
        }
        if (fr != NULL) {         /* likewise */
            const caic_real r = fr[i];
            c->hit[CAIC_SUP_LENGTH_FIT][i] = (uint8_t)(CAIC_FINITE(r) && absr(r) > fit_max);
        }
        if (flags != NULL) {
            c->hit[CAIC_SUP_LOAD_SUM][i] = (uint8_t)((flags[i] & (CAIC_COORD_LOAD_SUM | CAIC_COORD_TORQUE)) != 0u);
            c->hit[CAIC_SUP_CMD_SAT][i] = (uint8_t)((flags[i] & CAIC_COORD_CMD_SAT) != 0u);
        }
    }
    if (in->theta_rad != NULL) {
        for (i = 0; i < s->n_joints; ++i) {
            const caic_real th = in->theta_rad[i];
            c->hit[CAIC_SUP_JOINT_RANGE][i] = (uint8_t)(!CAIC_FINITE(th) || absr(th) > cfg->joint_max_rad);
        }
    }
    {   /* STATICS on the low-passed residual; a non-finite residual is its inputs' fault: not this
           check's, and like a missing one it leaves the filter as it was */
        const caic_real a = cfg->dt_s / (cfg->statics_filter_s + cfg->dt_s);
        for (i = 0; i < s->n_joints; ++i) {
            caic_real f = last->statics_f[i];   /* from 0 at init: one cycle's transient is a tenth */
            if (in->statics_r != NULL && CAIC_FINITE(in->statics_r[i])) {
                f += a * (in->statics_r[i] - f);
                c->hit[CAIC_SUP_STATICS][i] = (uint8_t)(absr(f) > cfg->statics_max_Nm);
            }
            if (next != NULL) next->statics_f[i] = f;
        }
    }
    c->hit[CAIC_SUP_STALE][0] = (uint8_t)(in->has_seq && last->primed && in->seq == last->seq_prev);
    if (next != NULL) {
        next->seq_prev = in->has_seq ? in->seq : last->seq_prev;
        next->primed = 1u;
    }
}

/* 1 when some entry of a check's row of conditions is set (the row read a word at a time: past
   the check's extent the row is 0 from evaluate's memset) */
typedef char caic_sup_rows_in_words[CAIC_SUP_MAX % 4u == 0u ? 1 : -1];
static int any_hit(const uint8_t *row)
{
    uint32_t w[CAIC_SUP_MAX / 4u], z = 0u;
    size_t k;
    memcpy(w, row, sizeof w);
    for (k = 0; k < CAIC_SUP_MAX / 4u; ++k) z |= w[k];
    return z != 0u;
}

static size_t extent(const caic_sup *s, int check)
{
    if (check == CAIC_SUP_JOINT_RANGE || check == CAIC_SUP_STATICS) return s->n_joints;
    if (check == CAIC_SUP_STALE) return 1u;
    return s->m;
}

static void record(caic_sup *s, const caic_sup_in *in, caic_sup_state state, uint32_t active)
{
    size_t i, k, m = s->m;
    caic_real *row;
    if (s->bb == NULL || s->bb_rows == 0u) return;
    row = s->bb + s->bb_head * caic_sup_row_len(m);
    row[0] = (caic_real)s->cycle;
    row[1] = (caic_real)state;
    row[2] = (caic_real)active;
    for (i = 0; i < m; ++i) {
        row[3u + i] = in->T_N[i];
        row[3u + m + i] = in->l_m[i];
        row[3u + 2u * m + i] = in->cmd != NULL ? in->cmd[i] : CAIC_R(0.0);
        for (k = 0; k < 4u; ++k) row[3u + 3u * m + 4u * i + k] = in->w != NULL ? in->w[4u * i + k] : CAIC_R(0.0);
        row[3u + 7u * m + i] = in->flags != NULL ? (caic_real)in->flags[i] : CAIC_R(0.0);
    }
    s->bb_head = (s->bb_head + 1u) % s->bb_rows;
    if (s->bb_count < s->bb_rows) s->bb_count++;
}

caic_status caic_sup_step(caic_sup *s, const caic_sup_in *in, caic_sup_out *out)
{
    conditions c;
    caic_sup_slot *last, *next;
    uint32_t active = 0u, stale;
    caic_sup_state state;
    size_t i;
    int check, cause_check = -1, cause_index = -1;
    if (s == NULL || in == NULL || out == NULL || in->T_N == NULL || in->l_m == NULL) return CAIC_ERR_NULL;
    if (s->has_pending) {   /* a new config, at this cycle's boundary */
        s->cfg = s->pending;
        s->has_pending = 0u;
    }
    last = &s->slot[s->cur];
    next = &s->slot[s->cur ^ 1u];
    evaluate(s, in, last, next, &c);
    state = s->state;
    stale = next->counting;   /* the rows of the slot's last use that hold a count */
    next->counting = 0u;
    for (check = 0; check < CAIC_SUP_N_CHECKS; ++check) {
        const caic_sup_rule r = s->cfg.rule[check];
        const size_t n_of = extent(s, check);   /* counters past it stay 0 from init */
        if (r.reaction == CAIC_SUP_OFF || !any_hit(c.hit[check])) {
            /* nothing counts: the row all 0, written only where the slot holds a count */
            if (stale & (1u << check)) {
                for (i = 0; i < n_of; ++i) next->count[check][i] = 0u;
            }
            continue;
        }
        {   /* the counts; the first index at its debounce is the check's (its reaction is one) */
            const unsigned debounce = r.debounce == 0u ? 1u : r.debounce;
            const uint8_t *hit = c.hit[check];
            const uint16_t *was = last->count[check];
            uint16_t *now = next->count[check];
            int fired = -1;
            for (i = 0; i < n_of; ++i) {
                const uint16_t n = hit[i] ? (uint16_t)(was[i] < UINT16_MAX ? was[i] + 1u : UINT16_MAX) : 0u;
                now[i] = n;
                if (fired < 0 && n != 0u && n >= debounce) fired = (int)i;
            }
            next->counting |= 1u << check;   /* a hit is a count (of at least 1) */
            if (fired >= 0) {
                active |= 1u << check;
                if (s->first_check < 0) {
                    s->first_check = check;
                    s->first_index = fired;
                    s->first_cycle = s->cycle;
                }
                if ((caic_sup_state)r.reaction > state) {
                    state = (caic_sup_state)r.reaction;
                    cause_check = check;
                    cause_index = fired;
                }
            }
        }
    }
    if (state == CAIC_SUP_HOLD && s->state != CAIC_SUP_HOLD) {   /* entering HOLD: the ramp's start */
        s->hold_start = s->cycle;
        for (i = 0; i < s->m; ++i) {
            s->hold_from_N[i] = CAIC_FINITE(in->T_N[i]) ? in->T_N[i] : s->preload_N[i];
        }
    }
    if (state > s->state && s->cause_check < 0) {   /* the first fault that moved the state */
        s->cause_check = cause_check;
        s->cause_index = cause_index;
        s->cause_cycle = s->cycle;
    }
    s->latched |= active;
    s->state = state;
    s->cur ^= 1u;
    if (state == CAIC_SUP_HOLD && out->hold_T_N != NULL) {
        const caic_real t = (caic_real)(s->cycle - s->hold_start) * s->cfg.dt_s;
        const caic_real f = s->cfg.hold_ramp_s > CAIC_R(0.0) && t < s->cfg.hold_ramp_s ? t / s->cfg.hold_ramp_s : CAIC_R(1.0);
        for (i = 0; i < s->m; ++i) {
            out->hold_T_N[i] = s->hold_from_N[i] + (s->preload_N[i] - s->hold_from_N[i]) * f;
        }
    }
    record(s, in, state, active);
    out->state = state;
    out->active = active;
    out->latched = s->latched;
    out->first_check = s->first_check;
    out->first_index = s->first_index;
    out->first_cycle = s->first_cycle;
    out->cause_check = s->cause_check;
    out->cause_index = s->cause_index;
    out->cause_cycle = s->cause_cycle;
    s->cycle++;
    return CAIC_OK;
}

caic_status caic_sup_reset(caic_sup *s, const caic_sup_in *in)
{
    conditions c;
    size_t i;
    int check;
    if (s == NULL || in == NULL || in->T_N == NULL || in->l_m == NULL) return CAIC_ERR_NULL;
    evaluate(s, in, &s->slot[s->cur], NULL, &c);
    for (check = 0; check < CAIC_SUP_N_CHECKS; ++check) {
        if (s->cfg.rule[check].reaction == CAIC_SUP_OFF) continue;
        for (i = 0; i < extent(s, check); ++i) {
            if (c.hit[check][i]) return CAIC_ERR_SUP_CAUSE;
        }
    }
    s->state = CAIC_SUP_RUN;
    s->latched = 0u;
    s->first_check = -1;
    s->first_index = -1;
    s->cause_check = -1;
    s->cause_index = -1;
    memset(s->slot[s->cur].count, 0, sizeof s->slot[s->cur].count);
    s->slot[s->cur].counting = 0u;
    return CAIC_OK;
}

caic_status caic_sup_blackbox(const caic_sup *s, size_t *first, size_t *count)
{
    if (s == NULL || first == NULL || count == NULL) return CAIC_ERR_NULL;
    *count = s->bb_count;
    *first = s->bb_count < s->bb_rows ? 0u : s->bb_head;
    return CAIC_OK;
}
