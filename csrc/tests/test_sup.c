/* The supervisor: checks with their debounce, reactions, the state machine that never goes back
 * without a reset, the reset refused while the cause holds, HOLD's ramp, reconfiguration at a cycle
 * boundary, the black box. */
#include <string.h>

#include "caic/caic_sup.h"
#include "tests.h"

static caic_sup_cfg base_cfg(void)
{
    caic_sup_cfg c;
    int i;
    memset(&c, 0, sizeof c);
    for (i = 0; i < CAIC_SUP_N_CHECKS; ++i) {
        c.rule[i].debounce = 1u;
        c.rule[i].reaction = CAIC_SUP_WARN;
    }
    c.rule[CAIC_SUP_OVER_TENSION].debounce = 3u;
    c.rule[CAIC_SUP_OVER_TENSION].reaction = CAIC_SUP_REACT_HOLD;
    c.rule[CAIC_SUP_SENSOR_NONFINITE].reaction = CAIC_SUP_REACT_STOP;
    c.rule[CAIC_SUP_CMD_SAT].reaction = CAIC_SUP_OFF;
    c.tension_noise_N = CAIC_R(2.0);
    c.tension_range_N = CAIC_R(5000.0);
    c.tension_step_N = CAIC_R(200.0);
    c.length_step_m = CAIC_R(0.005);
    c.stuck_band_N = CAIC_R(1.5);
    c.stuck_cmd = CAIC_R(0.2);
    c.slack_N = CAIC_R(5.0);
    c.joint_max_rad = CAIC_R(0.6);
    c.w_max = CAIC_R(1e6);
    c.hold_ramp_s = CAIC_R(0.1);
    c.following_max = CAIC_R(30.0);
    c.length_fit_m = CAIC_R(0.0005);
    c.statics_max_Nm = CAIC_R(0.3);
    c.dt_s = CAIC_R(0.01);
    for (i = 0; i < 3; ++i) c.T_max_N[i] = CAIC_R(425.0);
    return c;
}

static const caic_real pre[3] = {CAIC_R(100.0), CAIC_R(100.0), CAIC_R(100.0)};

static caic_sup_in input(const caic_real *T, const caic_real *l, const caic_real *cmd)
{
    caic_sup_in in;
    memset(&in, 0, sizeof in);
    in.T_N = T;
    in.l_m = l;
    in.cmd = cmd;
    return in;
}

static void over_tension_debounces_then_holds_and_stays_latched(ctest *t)
{
    static caic_sup s;
    caic_sup_cfg c = base_cfg();
    caic_real hot[3] = {CAIC_R(100.0), CAIC_R(500.0), CAIC_R(100.0)};
    const caic_real ok[3] = {CAIC_R(100.0), CAIC_R(100.0), CAIC_R(100.0)};
    const caic_real l[3] = {CAIC_R(0.03), CAIC_R(0.03), CAIC_R(0.03)};
    caic_real hold[3];
    caic_sup_out out;
    caic_sup_in in = input(hot, l, NULL);
    int k;
    memset(&out, 0, sizeof out);
    out.hold_T_N = hold;
    CHECK(t, caic_sup_init(&s, &c, 3u, 2u, pre, NULL, 0u) == CAIC_OK);
    for (k = 0; k < 2; ++k) {   /* two cycles over: not yet */
        CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
        CHECK(t, out.state == CAIC_SUP_RUN && out.latched == 0u);
    }
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);   /* the third: HOLD, cable 2 named */
    CHECK(t, out.state == CAIC_SUP_HOLD && (out.latched & (1u << CAIC_SUP_OVER_TENSION)));
    CHECK(t, out.first_check == CAIC_SUP_OVER_TENSION && out.first_index == 1 && out.first_cycle == 2u);
    CHECK_CLOSE(t, hold[1], 500.0, 1e-6, 1e-6);   /* the ramp starts where the tension was */
    in = input(ok, l, NULL);
    for (k = 0; k < 20; ++k) CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    CHECK(t, out.state == CAIC_SUP_HOLD && out.active == 0u && (out.latched & (1u << CAIC_SUP_OVER_TENSION)));
    CHECK_CLOSE(t, hold[1], 100.0, 1e-6, 1e-6);   /* ramped to the preload over 0.1 s */
    CHECK(t, caic_sup_reset(&s, &in) == CAIC_OK);
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    CHECK(t, out.state == CAIC_SUP_RUN && out.latched == 0u && out.first_check == -1);
}

/* a count runs only over consecutive cycles: over-tension for 2 cycles, a quiet cycle, 2 more, a
 * quiet one (each slot's counters then held a count, and must read 0), 2 more: never the 3 its
 * debounce asks; then 3 in a row: HOLD */
static void a_quiet_cycle_starts_the_debounce_again(ctest *t)
{
    static caic_sup s;
    caic_sup_cfg c = base_cfg();
    const caic_real hot[3] = {CAIC_R(100.0), CAIC_R(500.0), CAIC_R(100.0)};
    const caic_real ok[3] = {CAIC_R(100.0), CAIC_R(100.0), CAIC_R(100.0)};
    const caic_real l[3] = {CAIC_R(0.03), CAIC_R(0.03), CAIC_R(0.03)};
    const int hot_at[12] = {1, 1, 0, 1, 1, 0, 1, 1, 0, 1, 1, 1};
    caic_sup_out out;
    caic_sup_in in;
    int k;
    memset(&out, 0, sizeof out);
    CHECK(t, caic_sup_init(&s, &c, 3u, 2u, pre, NULL, 0u) == CAIC_OK);
    for (k = 0; k < 12; ++k) {
        in = input(hot_at[k] ? hot : ok, l, NULL);
        CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
        CHECK(t, out.state == (k == 11 ? CAIC_SUP_HOLD : CAIC_SUP_RUN));
    }
}

static void a_reset_is_refused_while_the_cause_holds_and_stop_never_goes_back(ctest *t)
{
    static caic_sup s;
    caic_sup_cfg c = base_cfg();
    caic_real T[3] = {CAIC_R(100.0), CAIC_R(100.0), CAIC_R(100.0)};
    const caic_real l[3] = {CAIC_R(0.03), CAIC_R(0.03), CAIC_R(0.03)};
    caic_sup_out out;
    caic_sup_in in = input(T, l, NULL);
    memset(&out, 0, sizeof out);
    CHECK(t, caic_sup_init(&s, &c, 3u, 0u, pre, NULL, 0u) == CAIC_OK);
    T[0] = (caic_real)NAN;   /* a sensor gives NaN: a check, not an error */
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    CHECK(t, out.state == CAIC_SUP_STOP && out.first_check == CAIC_SUP_SENSOR_NONFINITE && out.first_index == 0);
    CHECK(t, caic_sup_reset(&s, &in) == CAIC_ERR_SUP_CAUSE);
    T[0] = CAIC_R(600.0);    /* a HOLD-reaction fault after STOP: still STOP */
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    CHECK(t, out.state == CAIC_SUP_STOP && out.first_check == CAIC_SUP_SENSOR_NONFINITE);
    T[0] = CAIC_R(100.0);
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    CHECK(t, out.state == CAIC_SUP_STOP);   /* the cause gone: still STOP until reset */
    CHECK(t, caic_sup_reset(&s, &in) == CAIC_OK);
}

static void sensor_steps_stale_feedback_and_a_stuck_tension_are_seen(ctest *t)
{
    static caic_sup s;
    caic_sup_cfg c = base_cfg();
    caic_real T[3] = {CAIC_R(100.0), CAIC_R(100.0), CAIC_R(100.0)};
    caic_real l[3] = {CAIC_R(0.03), CAIC_R(0.03), CAIC_R(0.03)};
    caic_real cmd[3] = {CAIC_R(0.0), CAIC_R(0.0), CAIC_R(0.0)};
    caic_sup_out out;
    caic_sup_in in = input(T, l, cmd);
    int k;
    memset(&out, 0, sizeof out);
    c.rule[CAIC_SUP_STUCK].debounce = 5u;
    CHECK(t, caic_sup_init(&s, &c, 3u, 0u, pre, NULL, 0u) == CAIC_OK);
    in.has_seq = 1u;
    in.seq = 7u;
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK && out.active == 0u);
    T[2] = CAIC_R(400.0);    /* +300 N in one cycle */
    l[1] = CAIC_R(0.04);     /* +10 mm in one cycle */
    in.seq = 8u;
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    CHECK(t, (out.active & (1u << CAIC_SUP_TENSION_STEP)) && (out.active & (1u << CAIC_SUP_LENGTH_STEP)));
    CHECK(t, !(out.active & (1u << CAIC_SUP_STALE)));
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);   /* the same sequence number again */
    CHECK(t, (out.active & (1u << CAIC_SUP_STALE)) && !(out.active & (1u << CAIC_SUP_TENSION_STEP)));
    for (k = 0; k < 8; ++k) {   /* the command ramps, cable 1's tension does not move */
        cmd[0] = CAIC_R(0.1) * (caic_real)(k + 1);
        in.seq = 20u + (uint32_t)k;
        CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    }
    CHECK(t, (out.active & (1u << CAIC_SUP_STUCK)) && out.state == CAIC_SUP_RUN);   /* WARN */
    CHECK(t, (out.latched & (1u << CAIC_SUP_STALE)) != 0u);
}

static void a_bad_config_is_named_and_a_new_one_swaps_at_the_next_cycle(ctest *t)
{
    static caic_sup s, before;
    caic_sup_cfg c = base_cfg(), bad;
    const caic_real T[3] = {CAIC_R(300.0), CAIC_R(100.0), CAIC_R(100.0)};
    const caic_real l[3] = {CAIC_R(0.03), CAIC_R(0.03), CAIC_R(0.03)};
    caic_real bb[3 * 27];
    size_t first, count;
    caic_sup_out out;
    caic_sup_in in = input(T, l, NULL);
    int k;
    memset(&out, 0, sizeof out);
    bad = c;
    bad.T_max_N[2] = CAIC_R(1.0);
    CHECK(t, caic_sup_check(&bad, 3u) == CAIC_ERR_SUP_T_MAX);
    bad = c;
    bad.rule[4].reaction = 9u;
    CHECK(t, caic_sup_init(&s, &bad, 3u, 0u, pre, NULL, 0u) == CAIC_ERR_SUP_RULE);
    bad = c;
    bad.length_step_m = CAIC_R(0.0);
    CHECK(t, caic_sup_check(&bad, 3u) == CAIC_ERR_SUP_LENGTH_STEP);
    CHECK(t, caic_sup_init(&s, &c, 3u, CAIC_SUP_MAX_JOINTS + 1u, pre, NULL, 0u) == CAIC_ERR_SUP_JOINTS);
    CHECK(t, caic_sup_row_len(3u) == 27u);
    CHECK(t, caic_sup_init(&s, &c, 3u, 0u, pre, bb, 3u) == CAIC_OK);
    memcpy(&before, &s, sizeof s);
    bad = c;
    bad.slack_N = (caic_real)NAN;
    CHECK(t, caic_sup_configure(&s, &bad) == CAIC_ERR_SUP_SLACK);
    bad = c;
    bad.following_max = CAIC_R(0.0);
    CHECK(t, caic_sup_configure(&s, &bad) == CAIC_ERR_SUP_FOLLOWING);
    bad = c;
    bad.length_fit_m = (caic_real)NAN;
    CHECK(t, caic_sup_configure(&s, &bad) == CAIC_ERR_SUP_LENGTH_FIT);
    CHECK(t, memcmp(&s, &before, sizeof s) == 0);   /* refused whole: nothing changed */
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK && out.state == CAIC_SUP_RUN);   /* 300 < 425 */
    bad = c;
    for (k = 0; k < 3; ++k) bad.T_max_N[k] = CAIC_R(250.0);
    bad.rule[CAIC_SUP_OVER_TENSION].debounce = 1u;
    CHECK(t, caic_sup_configure(&s, &bad) == CAIC_OK);
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);   /* swapped at this cycle's start */
    CHECK(t, out.state == CAIC_SUP_HOLD && out.first_cycle == 1u);
    for (k = 0; k < 3; ++k) CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    CHECK(t, caic_sup_blackbox(&s, &first, &count) == CAIC_OK && count == 3u && first == 2u);
    CHECK_CLOSE(t, bb[first * 27u], 2.0, 0.0, 1e-9);       /* the oldest row held: cycle 2 */
    CHECK_CLOSE(t, bb[first * 27u + 1u], 1.0, 0.0, 1e-9);  /* in HOLD */
    CHECK_CLOSE(t, bb[first * 27u + 3u], 300.0, 0.0, 1e-9);
}

/* a drive that does not follow: the error beyond its bound for the debounce, then the reaction;
 * no error given (NULL) or a non-finite one (another check's business) is not this check's */
static void a_following_error_held_for_its_debounce_stops(ctest *t)
{
    static caic_sup s;
    caic_sup_cfg c = base_cfg();
    caic_real T[3] = {CAIC_R(100.0), CAIC_R(100.0), CAIC_R(100.0)};
    caic_real l[3] = {CAIC_R(0.03), CAIC_R(0.03), CAIC_R(0.03)};
    caic_real e[3] = {CAIC_R(5.0), CAIC_R(-29.0), CAIC_R(0.0)};
    caic_sup_out out;
    caic_sup_in in = input(T, l, NULL);
    int k;
    memset(&out, 0, sizeof out);
    c.rule[CAIC_SUP_FOLLOWING].debounce = 4u;
    c.rule[CAIC_SUP_FOLLOWING].reaction = CAIC_SUP_REACT_STOP;
    CHECK(t, caic_sup_init(&s, &c, 3u, 0u, pre, NULL, 0u) == CAIC_OK);
    in.following_e = e;
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK && out.active == 0u);   /* within 30 */
    e[2] = CAIC_R(-31.0);   /* cable 3 stops following */
    T[0] = CAIC_R(350.0);   /* and cable 1 steps by 250 N: a WARN, the first fault */
    for (k = 0; k < 3; ++k) {
        CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK && out.state == CAIC_SUP_RUN);
    }
    CHECK(t, out.first_check == CAIC_SUP_TENSION_STEP && out.first_index == 0 && out.cause_check == -1);
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);   /* the 4th cycle in a row */
    CHECK(t, out.state == CAIC_SUP_STOP && out.first_check == CAIC_SUP_TENSION_STEP);
    CHECK(t, out.cause_check == CAIC_SUP_FOLLOWING && out.cause_index == 2 && out.cause_cycle == 4u);
    T[0] = CAIC_R(100.0);
    CHECK(t, caic_sup_init(&s, &c, 3u, 0u, pre, NULL, 0u) == CAIC_OK);
    e[2] = (caic_real)NAN;
    for (k = 0; k < 6; ++k) CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    CHECK(t, !(out.latched & (1u << CAIC_SUP_FOLLOWING)));
    e[2] = CAIC_R(-31.0);
    in.following_e = NULL;
    for (k = 0; k < 6; ++k) CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    CHECK(t, out.state == CAIC_SUP_RUN);
}

/* lengths that fit no pose: a residual beyond its bound fires LENGTH_FIT on that cable */
static void lengths_that_fit_no_pose_are_seen(ctest *t)
{
    static caic_sup s;
    const caic_sup_cfg c = base_cfg();   /* WARN, debounce 1 */
    caic_real T[3] = {CAIC_R(100.0), CAIC_R(100.0), CAIC_R(100.0)};
    caic_real l[3] = {CAIC_R(0.03), CAIC_R(0.03), CAIC_R(0.03)};
    caic_real r[3] = {CAIC_R(0.0001), CAIC_R(-0.0004), CAIC_R(0.0)};
    caic_sup_out out;
    caic_sup_in in = input(T, l, NULL);
    memset(&out, 0, sizeof out);
    CHECK(t, caic_sup_init(&s, &c, 3u, 0u, pre, NULL, 0u) == CAIC_OK);
    in.fit_r = r;
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK && out.active == 0u);   /* within 0.5 mm */
    r[1] = CAIC_R(-0.0006);
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    CHECK(t, out.active == (1u << CAIC_SUP_LENGTH_FIT) && out.first_index == 1);
}

/* tensions that do not carry the mechanism's torques: a statics residual beyond its bound fires
   STATICS on that joint, while a non-finite one (its inputs' fault) does not (no filter here) */
static void tensions_that_carry_no_statics_are_seen(ctest *t)
{
    static caic_sup s;
    caic_sup_cfg c = base_cfg();   /* WARN, debounce 1 */
    caic_real T[3] = {CAIC_R(100.0), CAIC_R(100.0), CAIC_R(100.0)};
    caic_real l[3] = {CAIC_R(0.03), CAIC_R(0.03), CAIC_R(0.03)};
    caic_real r[2] = {CAIC_R(0.1), CAIC_R(-0.25)};
    caic_sup_out out;
    caic_sup_in in = input(T, l, NULL);
    memset(&out, 0, sizeof out);
    CHECK(t, caic_sup_init(&s, &c, 3u, 2u, pre, NULL, 0u) == CAIC_OK);
    in.statics_r = r;
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK && out.active == 0u);   /* within 0.3 N m */
    r[1] = CAIC_R(-0.35);
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    CHECK(t, out.active == (1u << CAIC_SUP_STATICS) && out.first_check == CAIC_SUP_STATICS && out.first_index == 1);
    r[1] = (caic_real)NAN;
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK && out.active == 0u);
    c.statics_max_Nm = CAIC_R(0.0);
    CHECK(t, caic_sup_configure(&s, &c) == CAIC_ERR_SUP_STATICS);
    c.statics_max_Nm = CAIC_R(0.3);
    c.statics_filter_s = CAIC_R(-0.1);
    CHECK(t, caic_sup_configure(&s, &c) == CAIC_ERR_SUP_STATICS);
}

/* the residual is low-passed before its bound (statics_filter_s): noise that swings past the bound
   one cycle in two averages out; a bias passes once the filter has caught up, after the cycles
   the time constant says (dt 10 ms, tau 90 ms: a = 0.1; 0.5 N m held: 1 - 0.9^k > 0.6 at k = 9) */
static void the_statics_residual_is_filtered_before_its_bound(ctest *t)
{
    static caic_sup s;
    caic_sup_cfg c = base_cfg();   /* WARN, debounce 1 */
    caic_real T[3] = {CAIC_R(100.0), CAIC_R(100.0), CAIC_R(100.0)};
    caic_real l[3] = {CAIC_R(0.03), CAIC_R(0.03), CAIC_R(0.03)};
    caic_real r[2] = {CAIC_R(0.0), CAIC_R(0.0)};
    caic_sup_out out;
    caic_sup_in in = input(T, l, NULL);
    int k, first = -1;
    memset(&out, 0, sizeof out);
    c.statics_filter_s = CAIC_R(0.09);
    CHECK(t, caic_sup_init(&s, &c, 3u, 2u, pre, NULL, 0u) == CAIC_OK);
    in.statics_r = r;
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK && out.active == 0u);   /* the filter starts at 0 */
    for (k = 0; k < 40; ++k) {   /* +-0.5 N m alternating: the filter stays within 0.05 */
        r[0] = (k & 1) ? CAIC_R(0.5) : CAIC_R(-0.5);
        CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK && out.active == 0u);
    }
    r[0] = CAIC_R(0.0);
    for (k = 0; k < 40; ++k) CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);   /* settles near 0 */
    in.statics_r = NULL;   /* no residual: the filter holds */
    CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK && out.active == 0u);
    in.statics_r = r;
    r[1] = CAIC_R(0.5);
    for (k = 0; k < 30 && first < 0; ++k) {
        CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
        if (out.active & (1u << CAIC_SUP_STATICS)) first = k;
    }
    CHECK(t, first == 8 && out.first_index == 1);   /* 1 - 0.9^9 = 0.61 > 0.3/0.5: the 9th cycle (k = 8) */
}

/* STUCK by the nut's travel: a reading in its code while the length moves past stuck_length_m
   counts even where the command stands still; 0 leaves only the command's part; a reading that
   leaves its code moves the references on */
static void a_reading_that_holds_its_code_while_the_nut_travels_is_stuck(ctest *t)
{
    static caic_sup s;
    caic_sup_cfg c = base_cfg();
    caic_real T[3] = {CAIC_R(100.0), CAIC_R(100.0), CAIC_R(100.0)};
    caic_real l[3] = {CAIC_R(0.03), CAIC_R(0.03), CAIC_R(0.03)};
    caic_real cmd[3] = {CAIC_R(0.02), CAIC_R(0.02), CAIC_R(0.02)};
    caic_sup_out out;
    caic_sup_in in = input(T, l, cmd);
    int k, first = -1;
    memset(&out, 0, sizeof out);
    c.rule[CAIC_SUP_STUCK].debounce = 5u;
    c.rule[CAIC_SUP_STUCK].reaction = CAIC_SUP_REACT_STOP;
    c.length_step_m = CAIC_R(0.01);
    CHECK(t, caic_sup_init(&s, &c, 3u, 0u, pre, NULL, 0u) == CAIC_OK);   /* stuck_length_m 0: off */
    for (k = 0; k < 20; ++k) {   /* cable 2's nut travels 0.2 mm a cycle, its reading holds */
        l[1] = CAIC_R(0.03) + CAIC_R(0.0002) * (caic_real)(k + 1);
        CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
    }
    CHECK(t, out.latched == 0u && out.state == CAIC_SUP_RUN);
    c.stuck_length_m = CAIC_R(0.001);
    CHECK(t, caic_sup_init(&s, &c, 3u, 0u, pre, NULL, 0u) == CAIC_OK);
    for (k = 0; k < 20 && first < 0; ++k) {
        l[1] = CAIC_R(0.03) + CAIC_R(0.0002) * (caic_real)(k + 1);
        T[0] = k % 2 ? CAIC_R(100.0) : CAIC_R(102.0);   /* cable 1 leaves its code every cycle */
        l[0] = l[1];
        CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
        if (out.state == CAIC_SUP_STOP) first = k;
    }
    /* the reference at k = 0 (l = 30.2 mm); past 1 mm from k = 5 (31.2 mm), the 5th such at k = 9 */
    CHECK(t, first == 9 && out.cause_check == CAIC_SUP_STUCK && out.cause_index == 1);
    CHECK(t, !(out.latched & ~(1u << CAIC_SUP_STUCK)));   /* cable 1, moving with it, is not stuck */
    in.cmd = NULL;   /* no command: the length alone */
    CHECK(t, caic_sup_init(&s, &c, 3u, 0u, pre, NULL, 0u) == CAIC_OK);
    first = -1;
    for (k = 0; k < 20 && first < 0; ++k) {
        l[1] = CAIC_R(0.03) + CAIC_R(0.0002) * (caic_real)(k + 1);
        CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
        if (out.state == CAIC_SUP_STOP) first = k;
    }
    CHECK(t, first == 9 && out.cause_index == 1);
    c.stuck_length_m = CAIC_R(-1e-3);
    CHECK(t, caic_sup_check(&c, 3u) == CAIC_ERR_SUP_STUCK_BAND);
}

/* FOLLOWING by the drive's own side: a command of stall_cmd or more with the encoder still for
   the debounce stops, without any following error given; a nut that moves, or a smaller
   command, does not; 0 turns it off */
/* Cable 2 of three (the others commanded nothing, still) commanded cmd each cycle while its length
 * steps by dl [m] a cycle (dl < 0 winds in): the cycle (from 0) FOLLOWING stops the run with cable 2
 * named, debounce 4, within 10 cycles; -1 if it did not. The 10 ms cycle, 0.295 m/s at a command of
 * 1 (caic2dof.toml): 2.95 mm a cycle */
static int stall_cycle(ctest *t, caic_real stall_cmd, caic_real cmd_2, caic_real dl)
{
    static caic_sup s;
    caic_sup_cfg c = base_cfg();
    caic_real T[3] = {CAIC_R(100.0), CAIC_R(100.0), CAIC_R(100.0)};
    caic_real l[3] = {CAIC_R(0.03), CAIC_R(0.03), CAIC_R(0.03)};
    caic_real cmd[3] = {CAIC_R(0.0), CAIC_R(0.0), CAIC_R(0.0)};
    caic_sup_out out;
    caic_sup_in in = input(T, l, cmd);
    int k;
    memset(&out, 0, sizeof out);
    cmd[1] = cmd_2;
    c.rule[CAIC_SUP_FOLLOWING].debounce = 4u;
    c.rule[CAIC_SUP_FOLLOWING].reaction = CAIC_SUP_REACT_STOP;
    c.rule[CAIC_SUP_STUCK].reaction = CAIC_SUP_OFF;
    c.rule[CAIC_SUP_LENGTH_STEP].reaction = CAIC_SUP_OFF;
    c.stall_cmd = stall_cmd;
    c.stall_length_m = CAIC_R(5e-7);
    c.stall_speed_m_s = CAIC_R(0.295);
    CHECK(t, caic_sup_init(&s, &c, 3u, 0u, pre, NULL, 0u) == CAIC_OK);
    for (k = 0; k < 10; ++k) {
        l[1] = CAIC_R(0.03) + dl * (caic_real)(k + 1);
        CHECK(t, caic_sup_step(&s, &in, &out) == CAIC_OK);
        if (out.state == CAIC_SUP_STOP) {
            CHECK(t, out.cause_check == CAIC_SUP_FOLLOWING && out.cause_index == 1);
            return k;
        }
    }
    CHECK(t, out.latched == 0u);
    return -1;
}

static void a_drive_whose_motion_does_not_explain_its_command_is_not_following(ctest *t)
{
    /* the first cycle has no previous length: counts from k = 1, the 4th at k = 4 */
    CHECK(t, stall_cycle(t, CAIC_R(0.0), CAIC_R(-1.0), CAIC_R(0.0)) == -1);       /* stall_cmd 0: off */
    CHECK(t, stall_cycle(t, CAIC_R(0.5), CAIC_R(-0.6), CAIC_R(0.0)) == 4);        /* still at -0.6 */
    CHECK(t, stall_cycle(t, CAIC_R(0.5), CAIC_R(-0.4), CAIC_R(0.0)) == -1);       /* still at -0.4: below */
    CHECK(t, stall_cycle(t, CAIC_R(0.5), CAIC_R(0.6), CAIC_R(-4e-7)) == 4);       /* within half a count */
    /* a dead lead-screw nut pulled out by its cable at 1.1 um a cycle, the duty at -1 to pay out:
       the motion goes the commanded way but explains 0.0004 of the command */
    CHECK(t, stall_cycle(t, CAIC_R(0.5), CAIC_R(-1.0), CAIC_R(1.1e-6)) == 4);
    CHECK(t, stall_cycle(t, CAIC_R(0.5), CAIC_R(0.9), CAIC_R(-2e-3)) == -1);      /* 0.9 - 0.68: loaded, moving */
    CHECK(t, stall_cycle(t, CAIC_R(0.5), CAIC_R(-0.9), CAIC_R(2e-3)) == -1);      /* the same paying out */
    /* the bound: at 0.8 a step of (0.8 - 0.5) 2.95 mm explains all but 0.5 */
    CHECK(t, stall_cycle(t, CAIC_R(0.5), CAIC_R(0.8), CAIC_R(-8.7615e-4)) == 4);
    CHECK(t, stall_cycle(t, CAIC_R(0.5), CAIC_R(0.8), CAIC_R(-8.9385e-4)) == -1);
    /* driven against the command: a small one with the nut running the other way at 1.5 mm a
       cycle (0.2 + 0.51), a large one creeping the other way */
    CHECK(t, stall_cycle(t, CAIC_R(0.5), CAIC_R(0.2), CAIC_R(1.5e-3)) == 4);
    CHECK(t, stall_cycle(t, CAIC_R(0.5), CAIC_R(0.2), CAIC_R(-1.5e-3)) == -1);
    CHECK(t, stall_cycle(t, CAIC_R(0.5), CAIC_R(-0.6), CAIC_R(-2e-6)) == 4);
    CHECK(t, stall_cycle(t, CAIC_R(0.5), CAIC_R(0.0), CAIC_R(1.5e-3)) == 4);      /* nothing asked, driven fast */
    CHECK(t, stall_cycle(t, CAIC_R(0.5), CAIC_R(0.0), CAIC_R(1e-3)) == -1);
}

static void the_stall_bounds_are_checked_together(ctest *t)
{
    caic_sup_cfg c = base_cfg();
    CHECK(t, caic_sup_check(&c, 3u) == CAIC_OK);                 /* off, no speed needed */
    c.stall_cmd = CAIC_R(0.5);
    CHECK(t, caic_sup_check(&c, 3u) == CAIC_ERR_SUP_FOLLOWING);  /* on without the unloaded speed */
    c.stall_speed_m_s = CAIC_R(0.295);
    CHECK(t, caic_sup_check(&c, 3u) == CAIC_OK);
    c.stall_length_m = CAIC_R(-1.0);
    CHECK(t, caic_sup_check(&c, 3u) == CAIC_ERR_SUP_FOLLOWING);
    c.stall_length_m = CAIC_R(0.0);
    c.stall_speed_m_s = CAIC_R(-0.295);
    CHECK(t, caic_sup_check(&c, 3u) == CAIC_ERR_SUP_FOLLOWING);
    c.stall_speed_m_s = (caic_real)NAN;
    CHECK(t, caic_sup_check(&c, 3u) == CAIC_ERR_SUP_FOLLOWING);
}

const ctest_case sup_cases[] = {
    {"a_quiet_cycle_starts_the_debounce_again", a_quiet_cycle_starts_the_debounce_again},
    {"a_reading_that_holds_its_code_while_the_nut_travels_is_stuck", a_reading_that_holds_its_code_while_the_nut_travels_is_stuck},
    {"a_drive_whose_motion_does_not_explain_its_command_is_not_following", a_drive_whose_motion_does_not_explain_its_command_is_not_following},
    {"the_stall_bounds_are_checked_together", the_stall_bounds_are_checked_together},
    {"tensions_that_carry_no_statics_are_seen", tensions_that_carry_no_statics_are_seen},
    {"the_statics_residual_is_filtered_before_its_bound", the_statics_residual_is_filtered_before_its_bound},
    {"lengths_that_fit_no_pose_are_seen", lengths_that_fit_no_pose_are_seen},
    {"a_following_error_held_for_its_debounce_stops", a_following_error_held_for_its_debounce_stops},
    {"over_tension_debounces_then_holds_and_stays_latched", over_tension_debounces_then_holds_and_stays_latched},
    {"a_reset_is_refused_while_the_cause_holds_and_stop_never_goes_back", a_reset_is_refused_while_the_cause_holds_and_stop_never_goes_back},
    {"sensor_steps_stale_feedback_and_a_stuck_tension_are_seen", sensor_steps_stale_feedback_and_a_stuck_tension_are_seen},
    {"a_bad_config_is_named_and_a_new_one_swaps_at_the_next_cycle", a_bad_config_is_named_and_a_new_one_swaps_at_the_next_cycle},
};
const int sup_case_count = (int)(sizeof sup_cases / sizeof sup_cases[0]);
