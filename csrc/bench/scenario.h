/* The cycles the instruction counts measure, shared by bench_core.c (callgrind on the host) and
 * bench_m4f.c (qemu -icount on the emulated Cortex-M4F), so both count the same work:
 *  - sup: one supervisor step for m actuators, every check made (WARN, debounce 2), a black box
 *    of 64 rows, inputs inside every bound;
 *  - coord: one coordinator step (estimate, law, force loop, monitor) for m actuators, the 2-DOF
 *    rig's gains, a small tracking error that changes every cycle;
 *  - fit: the supervisor's pose fit for m cables (m/3 segments of the snake's geometry): one
 *    Gauss-Newton step a cycle with its residual, lengths that move a little every cycle. */
#ifndef CAIC_BENCH_SCENARIO_H
#define CAIC_BENCH_SCENARIO_H

#include <string.h>

#include "caic/caic.h"

static caic_sup sc_sup;
static caic_real sc_bb[64 * (3 + 8 * CAIC_SUP_MAX)];
static caic_real sc_T[CAIC_SUP_MAX], sc_l[CAIC_SUP_MAX], sc_cmd[CAIC_SUP_MAX], sc_e[CAIC_SUP_MAX], sc_r[CAIC_SUP_MAX], sc_w[4 * CAIC_SUP_MAX],
    sc_th[CAIC_SUP_MAX_JOINTS], sc_sr[CAIC_SUP_MAX_JOINTS];
static caic_sup_in sc_in;
static caic_sup_out sc_out;

static int sup_setup(size_t m)
{
    caic_sup_cfg c;
    size_t i;
    if (m == 0 || m > CAIC_SUP_MAX) return 1;
    memset(&c, 0, sizeof c);
    for (i = 0; i < CAIC_SUP_N_CHECKS; ++i) c.rule[i].debounce = 2u;   /* WARN: every check made */
    c.tension_noise_N = CAIC_R(3.0); c.tension_range_N = CAIC_R(5000.0); c.tension_step_N = CAIC_R(600.0);
    c.length_step_m = CAIC_R(0.004); c.stuck_band_N = CAIC_R(2.5); c.stuck_cmd = CAIC_R(0.3);
    c.slack_N = CAIC_R(5.0); c.joint_max_rad = CAIC_R(0.6); c.w_max = CAIC_R(1e4);
    c.hold_ramp_s = CAIC_R(1.0); c.following_max = CAIC_R(30.0); c.length_fit_m = CAIC_R(5e-4);
    c.statics_max_Nm = CAIC_R(0.3);
    c.statics_filter_s = CAIC_R(0.2);
    c.dt_s = CAIC_R(0.01);
    for (i = 0; i < m; ++i) {
        c.T_max_N[i] = CAIC_R(425.0);
        sc_T[i] = CAIC_R(100.0); sc_l[i] = CAIC_R(0.03); sc_cmd[i] = CAIC_R(0.0); sc_e[i] = CAIC_R(1.0); sc_r[i] = CAIC_R(1e-5);
        sc_w[4 * i] = sc_w[4 * i + 1] = sc_w[4 * i + 2] = CAIC_R(0.0); sc_w[4 * i + 3] = CAIC_R(300.0);
    }
    for (i = 0; i < CAIC_SUP_MAX_JOINTS; ++i) sc_th[i] = sc_sr[i] = CAIC_R(0.0);
    if (caic_sup_init(&sc_sup, &c, m, 2u * m / 3u, sc_T, sc_bb, 64u) != CAIC_OK) return 2;
    memset(&sc_in, 0, sizeof sc_in);
    memset(&sc_out, 0, sizeof sc_out);
    sc_in.T_N = sc_T; sc_in.l_m = sc_l; sc_in.cmd = sc_cmd; sc_in.w = sc_w; sc_in.theta_rad = sc_th;
    sc_in.following_e = sc_e;
    sc_in.fit_r = sc_r;
    sc_in.statics_r = sc_sr;
    return 0;
}

static int sup_run(long steps)
{
    long k;
    for (k = 0; k < steps; ++k) {
        sc_T[0] = CAIC_R(100.0) + (caic_real)(k % 7);   /* a little motion, inside every bound */
        if (caic_sup_step(&sc_sup, &sc_in, &sc_out) != CAIC_OK) return 3;
    }
    return 0;
}

static caic_coord sc_co;
static caic_real sc_cl[CAIC_COORD_MAX], sc_cT[CAIC_COORD_MAX], sc_ld[CAIC_COORD_MAX], sc_ldd[CAIC_COORD_MAX],
    sc_ccmd[CAIC_COORD_MAX], sc_u[CAIC_COORD_MAX], sc_Tn[CAIC_COORD_MAX];
static uint16_t sc_fl[CAIC_COORD_MAX];

static int coord_setup(size_t m)
{
    caic_coord_cfg c;
    caic_real pre[CAIC_COORD_MAX], w0[4 * CAIC_COORD_MAX];
    size_t i;
    if (m == 0 || m > CAIC_COORD_MAX) return 1;
    memset(&c, 0, sizeof c);
    c.aic.k = CAIC_R(0.0); c.aic.Kbar = CAIC_R(170.0); c.aic.Dbar = CAIC_R(170.0);
    c.aic.gamma1 = CAIC_R(20.0); c.aic.gamma2 = CAIC_R(20.0); c.aic.dt_s = CAIC_R(0.01);
    c.pid.kp = CAIC_R(0.002); c.pid.ki = CAIC_R(0.02); c.pid.kd = CAIC_R(0.0); c.pid.tau_d_s = CAIC_R(0.0);
    c.pid.out_min = CAIC_R(-1.0); c.pid.out_max = CAIC_R(1.0); c.pid.dt_s = CAIC_R(0.01);
    c.tau_v_s = CAIC_R(0.02); c.tension_min_N = CAIC_R(10.0); c.load_sum_max_N = CAIC_R(500.0);
    c.torque_arm_m = CAIC_R(0.0335); c.torque_tol_Nm = CAIC_R(5.0); c.ff_cmd_per_N = CAIC_R(3.13e-4);
    c.group = 3u;
    for (i = 0; i < m; ++i) {
        pre[i] = CAIC_R(100.0);
        w0[4 * i] = w0[4 * i + 1] = w0[4 * i + 2] = CAIC_R(0.0); w0[4 * i + 3] = CAIC_R(300.0);
        sc_cl[i] = CAIC_R(0.03); sc_ld[i] = CAIC_R(0.03); sc_ldd[i] = CAIC_R(0.0); sc_cT[i] = CAIC_R(100.0);
    }
    return caic_coord_init(&sc_co, &c, m, pre, w0) == CAIC_OK ? 0 : 2;
}

static int coord_run(long steps)
{
    const caic_coord_in in = {sc_cl, sc_cT, sc_ld, sc_ldd, NULL, NULL, NULL};
    caic_coord_out out = {sc_ccmd, sc_u, sc_Tn, NULL, NULL, sc_fl};
    long k;
    for (k = 0; k < steps; ++k) {
        sc_cl[0] = CAIC_R(0.03) + CAIC_R(1e-5) * (caic_real)(k % 5);   /* a small, changing error */
        sc_cT[0] = CAIC_R(100.0) + (caic_real)(k % 7);
        if (caic_coord_step(&sc_co, &in, &out) != CAIC_OK) return 3;
    }
    return 0;
}

static caic_kin_chain sc_chain;
static caic_kin_fit_work sc_fw;
static caic_real sc_fl_m[CAIC_KIN_MAX_CABLES], sc_fth[CAIC_KIN_MAX_JOINTS], sc_fr[CAIC_KIN_MAX_CABLES];

static int fit_setup(size_t m)
{
    caic_kin_segment segs[CAIC_KIN_MAX_SEG];
    caic_real th[CAIC_KIN_MAX_JOINTS];
    size_t j, n_seg = m / 3u;
    if (m % 3u != 0u || n_seg == 0u || n_seg > CAIC_KIN_MAX_SEG) return 1;
    for (j = 0; j < n_seg; ++j) {
        segs[j].R_m = CAIC_R(0.0335); segs[j].L_m = CAIC_R(0.015);
        segs[j].phi_rad = CAIC_R(0.2094) * (caic_real)j;   /* 12 degrees apart, as snake10 */
    }
    if (caic_kin_init(&sc_chain, segs, n_seg) != CAIC_OK) return 2;
    for (j = 0; j < 2u * n_seg; ++j) {
        th[j] = CAIC_R(0.05) * (caic_real)((j % 5u)) - CAIC_R(0.1);
        sc_fth[j] = CAIC_R(0.0);
    }
    return caic_kin_lengths(&sc_chain, th, sc_fl_m) == CAIC_OK ? 0 : 2;
}

static int fit_run(long steps)
{
    long k;
    for (k = 0; k < steps; ++k) {
        sc_fl_m[0] += CAIC_R(1e-6) * (caic_real)(k % 3 - 1);   /* lengths that move a little */
        if (caic_kin_fit(&sc_chain, sc_fl_m, 1u, sc_fth, sc_fr, &sc_fw) != CAIC_OK) return 3;
    }
    return 0;
}

#endif
