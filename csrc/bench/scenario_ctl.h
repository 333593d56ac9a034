/* Scenarios of the pose fit's parts and of the whole controller, beside bench/scenario.h's (which
 * another part of the bench owns): the same chain and lengths as its 'fit' (m/3 segments of the
 * snake's geometry, lengths that move a little every cycle), one Gauss-Newton step a cycle.
 *  - jacobian: the one-pass Jacobian alone (caic_kin_jacobian);
 *  - fit_seg: the per-segment fit (caic_kin_fit_seg) with its residual;
 *  - ctl_step: the whole controller's cycle (caic_ctl_step) while tracking eq. (32) on the same
 *    chain: lengths from counts, the desired pose and lengths, the coordinator, the pose fit (the
 *    per-segment one, or ctl_step_full's whole normal equations) and the supervisor with every
 *    check made (WARN, debounce 2, as scenario.h's), the statics check's residual from a statics
 *    model (statics_check) among them, feedback inside every bound (the 0..6 N wobble of cable 0
 *    is up to 0.2 N m on a joint: the statics bound is 0.3 N m here). */
#ifndef CAIC_BENCH_SCENARIO_CTL_H
#define CAIC_BENCH_SCENARIO_CTL_H

#include <string.h>

#include "caic/caic.h"

static caic_kin_chain sk_chain;
static caic_kin_fit_work sk_fw;
static caic_real sk_l[CAIC_KIN_MAX_CABLES], sk_th[CAIC_KIN_MAX_JOINTS], sk_r[CAIC_KIN_MAX_CABLES];

static int kin_setup(size_t m)
{
    caic_kin_segment segs[CAIC_KIN_MAX_SEG];
    caic_real th[CAIC_KIN_MAX_JOINTS];
    size_t j, n_seg = m / 3u;
    if (m % 3u != 0u || n_seg == 0u || n_seg > CAIC_KIN_MAX_SEG) return 1;
    for (j = 0; j < n_seg; ++j) {
        segs[j].R_m = CAIC_R(0.0335); segs[j].L_m = CAIC_R(0.015);
        segs[j].phi_rad = CAIC_R(0.2094) * (caic_real)j;   /* 12 degrees apart, as snake10 */
    }
    if (caic_kin_init(&sk_chain, segs, n_seg) != CAIC_OK) return 2;
    for (j = 0; j < 2u * n_seg; ++j) {
        th[j] = CAIC_R(0.05) * (caic_real)((j % 5u)) - CAIC_R(0.1);
        sk_th[j] = CAIC_R(0.0);
    }
    return caic_kin_lengths(&sk_chain, th, sk_l) == CAIC_OK ? 0 : 2;
}

static int jacobian_run(long steps)
{
    long k;
    for (k = 0; k < steps; ++k) {
        sk_th[0] += CAIC_R(1e-6) * (caic_real)(k % 3 - 1);
        if (caic_kin_jacobian(&sk_chain, sk_th, sk_fw.J) != CAIC_OK) return 3;
    }
    return 0;
}

static int fit_seg_run(long steps)
{
    long k;
    for (k = 0; k < steps; ++k) {
        sk_l[0] += CAIC_R(1e-6) * (caic_real)(k % 3 - 1);   /* lengths that move a little */
        if (caic_kin_fit_seg(&sk_chain, sk_l, 1u, sk_th, sk_r, &sk_fw) != CAIC_OK) return 3;
    }
    return 0;
}

static caic_ctl sk_ctl;
static caic_ctl_out sk_out;
static int32_t sk_counts[CAIC_CTL_MAX];
static caic_real sk_T[CAIC_CTL_MAX];
static caic_ctl_in sk_in;

/* the scenario's flags beyond the per-segment fit */
#define SK_FULL 1u      /* the whole normal equations (caic_kin_fit) */
#define SK_NOW 2u       /* statics_now: the statics residual at this cycle's fitted pose */
#define SK_HOLES 4u     /* the guide holes' capstan band, hole_mu 0.15 (caic2dof.toml's hole_friction) */
#define SK_FF 8u        /* statics_ff: T_nom carries the statics at theta_d (snake10.toml's tension preset) */

static int ctl_setup_fit(size_t m, unsigned flags)
{
    caic_ctl_cfg c;
    size_t i, n_seg = m / 3u;
    if (m % 3u != 0u || n_seg == 0u || n_seg > CAIC_KIN_MAX_SEG) return 1;
    memset(&c, 0, sizeof c);
    c.n_seg = n_seg;
    for (i = 0; i < n_seg; ++i) {
        c.seg[i].R_m = CAIC_R(0.0335); c.seg[i].L_m = CAIC_R(0.015);
        c.seg[i].phi_rad = CAIC_R(0.2094) * (caic_real)i;
        c.segment_scale[i] = CAIC_R(1.0);
    }
    c.coord.aic.Kbar = CAIC_R(170.0); c.coord.aic.Dbar = CAIC_R(170.0);
    c.coord.aic.gamma1 = CAIC_R(20.0); c.coord.aic.gamma2 = CAIC_R(20.0); c.coord.aic.dt_s = CAIC_R(0.01);
    c.coord.pid.kp = CAIC_R(0.002); c.coord.pid.ki = CAIC_R(0.02);
    c.coord.pid.out_min = CAIC_R(-1.0); c.coord.pid.out_max = CAIC_R(1.0); c.coord.pid.dt_s = CAIC_R(0.01);
    c.coord.tau_v_s = CAIC_R(0.02); c.coord.tension_min_N = CAIC_R(10.0); c.coord.load_sum_max_N = CAIC_R(500.0);
    c.coord.torque_arm_m = CAIC_R(0.0335); c.coord.torque_tol_Nm = CAIC_R(20.0); c.coord.group = 3u;
    c.w0[3] = CAIC_R(300.0);
    c.calibrate = 1u;
    c.unit = CAIC_CTL_DUTY;
    for (i = 0; i < m; ++i) {
        c.preload_N[i] = CAIC_R(100.0);
        c.m_per_count[i] = CAIC_R(2e-6);
        c.sup.T_max_N[i] = CAIC_R(425.0);
        sk_counts[i] = 0;
        sk_T[i] = CAIC_R(100.0);
    }
    c.supervised = 1u;
    for (i = 0; i < CAIC_SUP_N_CHECKS; ++i) c.sup.rule[i].debounce = 2u;   /* WARN: every check made */
    c.sup.tension_noise_N = CAIC_R(3.0); c.sup.tension_range_N = CAIC_R(5000.0); c.sup.tension_step_N = CAIC_R(600.0);
    c.sup.length_step_m = CAIC_R(0.004); c.sup.stuck_band_N = CAIC_R(2.5); c.sup.stuck_cmd = CAIC_R(0.3);
    c.sup.slack_N = CAIC_R(5.0); c.sup.joint_max_rad = CAIC_R(0.6); c.sup.w_max = CAIC_R(1e4);
    c.sup.hold_ramp_s = CAIC_R(1.0); c.sup.following_max = CAIC_R(30.0); c.sup.length_fit_m = CAIC_R(5e-4);
    c.sup.statics_max_Nm = CAIC_R(0.3); c.sup.statics_filter_s = CAIC_R(0.2);
    c.statics_check = 1u;   /* the statics residual, through the fit's Jacobian */
    c.statics.gravity_mps2 = CAIC_R(9.81);
    for (i = 0; i < n_seg; ++i) {
        c.statics.support_Nm_per_rad[i] = CAIC_R(2.0); c.statics.disc_mass_kg[i] = CAIC_R(0.1);
        c.statics.disc_com_m[i] = CAIC_R(0.005); c.statics.cross_mass_kg[i] = CAIC_R(0.01);
    }
    c.sup.dt_s = CAIC_R(0.01);
    c.fit_method = (flags & SK_FULL) != 0u ? CAIC_CTL_FIT_FULL : CAIC_CTL_FIT_SEG;
    c.statics_now = (uint8_t)((flags & SK_NOW) != 0u);
    c.hole_mu = (flags & SK_HOLES) != 0u ? CAIC_R(0.15) : CAIC_R(0.0);
    c.statics_ff = (uint8_t)((flags & SK_FF) != 0u);
    c.fit_iterations = 1u;
    c.traj = CAIC_CTL_WAVE;
    c.period_s = CAIC_R(4.0); c.amplitude1_rad = CAIC_R(0.2); c.amplitude2_rad = CAIC_R(0.1);
    c.phase_lag_rad = CAIC_R(0.3);
    if (caic_ctl_init(&sk_ctl, &c, NULL, 0u) != CAIC_OK) return 2;
    memset(&sk_in, 0, sizeof sk_in);
    sk_in.counts = sk_counts;
    sk_in.T_N = sk_T;
    /* the calibration cycle: the encoders' zero, then tracking */
    return caic_ctl_step(&sk_ctl, &sk_in, &sk_out) == CAIC_OK && sk_out.phase == CAIC_CTL_CALIBRATE ? 0 : 2;
}

static int ctl_setup(size_t m) { return ctl_setup_fit(m, 0u); }
static int ctl_setup_full(size_t m) { return ctl_setup_fit(m, SK_FULL); }
/* what the shipped rig files run (caic.experiments.section6.controller on every supervised rig):
 * the full fit, the statics residual at this cycle's pose, the holes' capstan band */
static int ctl_setup_shipped(size_t m) { return ctl_setup_fit(m, SK_FULL | SK_NOW | SK_HOLES); }
/* and snake10.toml's tension preset, whose T_nom carries the statics at theta_d */
static int ctl_setup_shipped_ff(size_t m) { return ctl_setup_fit(m, SK_FULL | SK_NOW | SK_HOLES | SK_FF); }

static int ctl_run(long steps)
{
    long k;
    for (k = 0; k < steps; ++k) {
        sk_counts[0] += (int32_t)(k % 3 - 1);   /* a little motion, inside every bound */
        sk_T[0] = CAIC_R(100.0) + (caic_real)(k % 7);
        if (caic_ctl_step(&sk_ctl, &sk_in, &sk_out) != CAIC_OK || sk_out.phase != CAIC_CTL_TRACK) return 3;
    }
    return 0;
}

#endif
