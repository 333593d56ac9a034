/* Tests of caic_pid: each name says the behaviour it checks. */
#include <string.h>

#include "caic/caic_pid.h"
#include "ctest.h"
#include "tests.h"

static caic_pid_cfg cfg_of(caic_real kp, caic_real ki, caic_real kd, caic_real tau)
{
    caic_pid_cfg c;
    c.kp = kp;
    c.ki = ki;
    c.kd = kd;
    c.tau_d_s = tau;
    c.out_min = CAIC_R(-100.0);
    c.out_max = CAIC_R(100.0);
    c.dt_s = CAIC_R(0.01);
    return c;
}

static void init_rejects_each_bad_field_and_leaves_state(ctest *t)
{
    caic_pid_slot buf[2];
    caic_pid s, before;
    caic_pid_cfg c = cfg_of(CAIC_R(1.0), CAIC_R(1.0), CAIC_R(1.0), CAIC_R(0.02));
    CHECK(t, caic_pid_init(&s, &c, 1u, buf) == CAIC_OK);
    memcpy(&before, &s, sizeof s);
#define REJECT(field, value, status)                              \
    do {                                                          \
        caic_pid_cfg b = c;                                       \
        b.field = value;                                          \
        CHECK(t, caic_pid_init(&s, &b, 1u, buf) == (status));     \
        CHECK(t, memcmp(&s, &before, sizeof s) == 0);             \
    } while (0)
    REJECT(kp, CAIC_R(-1.0), CAIC_ERR_PID_KP);
    REJECT(kp, (caic_real)NAN, CAIC_ERR_PID_KP);
    REJECT(ki, CAIC_R(-1.0), CAIC_ERR_PID_KI);
    REJECT(kd, (caic_real)INFINITY, CAIC_ERR_PID_KD);
    REJECT(tau_d_s, CAIC_R(-0.01), CAIC_ERR_PID_TAU_D);
    REJECT(out_min, (caic_real)NAN, CAIC_ERR_PID_OUT_MIN);
    REJECT(out_max, CAIC_R(-100.0), CAIC_ERR_PID_OUT_MAX);
    REJECT(out_max, (caic_real)INFINITY, CAIC_ERR_PID_OUT_MAX);
    REJECT(dt_s, CAIC_R(0.0), CAIC_ERR_DT);
#undef REJECT
    CHECK(t, caic_pid_init(&s, &c, 0u, buf) == CAIC_ERR_COUNT);
    CHECK(t, caic_pid_init(&s, NULL, 1u, buf) == CAIC_ERR_NULL);
    CHECK(t, memcmp(&s, &before, sizeof s) == 0);
}

/* kp=2, ki=10, kd=0.1, tau=0.01, dt=0.01: a = 0.5, b = kd/(tau+dt) = 5. Setpoint 1, y = 0, 0.2, 0.5:
 *   k=0: P=2.0, I=0.10, D=0            -> 2.10
 *   k=1: P=1.6, I=0.18, D=-5*0.2=-1.0  -> 0.78
 *   k=2: P=1.0, I=0.23, D=0.5*-1-5*0.3 -> -0.77 */
static void step_response_matches_hand_computed_case(ctest *t)
{
    caic_pid_slot buf[2];
    caic_pid s;
    caic_pid_cfg c = cfg_of(CAIC_R(2.0), CAIC_R(10.0), CAIC_R(0.1), CAIC_R(0.01));
    const caic_real sp[1] = {CAIC_R(1.0)};
    const caic_real y[3] = {CAIC_R(0.0), CAIC_R(0.2), CAIC_R(0.5)};
    const double expect[3] = {2.10, 0.78, -0.77};
    caic_real out[1];
    int k;
    CHECK(t, caic_pid_init(&s, &c, 1u, buf) == CAIC_OK);
    for (k = 0; k < 3; ++k) {
        CHECK(t, caic_pid_step(&s, sp, y + k, NULL, out) == CAIC_OK);
        CHECK_CLOSE(t, out[0], expect[k], CTEST_RTOL * 10.0, 1.0);
    }
}

static void first_sample_and_setpoint_steps_do_not_kick_the_derivative(ctest *t)
{
    caic_pid_slot buf[2];
    caic_pid s;
    caic_pid_cfg c = cfg_of(CAIC_R(0.0), CAIC_R(0.0), CAIC_R(50.0), CAIC_R(0.02));
    caic_real sp[1] = {CAIC_R(0.0)};
    const caic_real y[1] = {CAIC_R(80.0)};
    caic_real out[1];
    CHECK(t, caic_pid_init(&s, &c, 1u, buf) == CAIC_OK);
    CHECK(t, caic_pid_step(&s, sp, y, NULL, out) == CAIC_OK);
    CHECK(t, out[0] == CAIC_R(0.0));
    sp[0] = CAIC_R(500.0);
    CHECK(t, caic_pid_step(&s, sp, y, NULL, out) == CAIC_OK);
    CHECK(t, out[0] == CAIC_R(0.0));
    caic_pid_reset(&s);
    CHECK(t, caic_pid_step(&s, sp, y, NULL, out) == CAIC_OK);
    CHECK(t, out[0] == CAIC_R(0.0));
}

static void output_stays_within_limits(ctest *t)
{
    caic_pid_slot buf[4];
    caic_pid s;
    caic_pid_cfg c = cfg_of(CAIC_R(10.0), CAIC_R(5.0), CAIC_R(1.0), CAIC_R(0.0));
    const caic_real sp[2] = {CAIC_R(1e6), CAIC_R(-1e6)};
    caic_real y[2] = {CAIC_R(0.0), CAIC_R(0.0)};
    caic_real out[2];
    int k;
    CHECK(t, caic_pid_init(&s, &c, 2u, buf) == CAIC_OK);
    for (k = 0; k < 50; ++k) {
        y[0] = (caic_real)(k % 7) * CAIC_R(1000.0);
        y[1] = -y[0];
        CHECK(t, caic_pid_step(&s, sp, y, NULL, out) == CAIC_OK);
        CHECK(t, out[0] <= c.out_max && out[0] >= c.out_min);
        CHECK(t, out[1] <= c.out_max && out[1] >= c.out_min);
    }
    CHECK(t, out[0] == c.out_max && out[1] == c.out_min);
}

static void integrator_stops_growing_when_saturated_and_recovers(ctest *t)
{
    caic_pid_slot buf[2];
    caic_pid s;
    caic_pid_cfg c = cfg_of(CAIC_R(1.0), CAIC_R(100.0), CAIC_R(0.0), CAIC_R(0.0));
    caic_real sp[1] = {CAIC_R(500.0)};
    const caic_real y[1] = {CAIC_R(0.0)};
    caic_real out[1], i_sat, i_now;
    int k;
    c.out_max = CAIC_R(600.0);
    c.out_min = CAIC_R(-600.0);
    CHECK(t, caic_pid_init(&s, &c, 1u, buf) == CAIC_OK);
    for (k = 0; k < 200; ++k) {
        CHECK(t, caic_pid_step(&s, sp, y, NULL, out) == CAIC_OK);
    }
    CHECK(t, out[0] == c.out_max);
    CHECK(t, caic_pid_integrators(&s, &i_sat) == CAIC_OK);
    CHECK(t, i_sat <= c.out_max); /* it stopped once the output reached the limit */
    CHECK(t, i_sat > CAIC_R(0.0));
    /* reverse the error: the output leaves saturation on the next sample, no unwinding delay */
    sp[0] = CAIC_R(-5.0);
    CHECK(t, caic_pid_step(&s, sp, y, NULL, out) == CAIC_OK);
    CHECK(t, out[0] < c.out_max);
    CHECK(t, caic_pid_integrators(&s, &i_now) == CAIC_OK);
    CHECK(t, i_now < i_sat); /* and the integrator shrinks */
}

static void external_saturation_flag_blocks_growth_but_allows_shrinking(ctest *t)
{
    caic_pid_slot buf[2];
    caic_pid s;
    caic_pid_cfg c = cfg_of(CAIC_R(0.0), CAIC_R(10.0), CAIC_R(0.0), CAIC_R(0.0));
    caic_real sp[1] = {CAIC_R(1.0)};
    const caic_real y[1] = {CAIC_R(0.0)};
    const uint8_t sat[1] = {1u};
    caic_real out[1];
    CHECK(t, caic_pid_init(&s, &c, 1u, buf) == CAIC_OK);
    CHECK(t, caic_pid_step(&s, sp, y, NULL, out) == CAIC_OK);
    CHECK_CLOSE(t, out[0], 0.1, CTEST_RTOL * 10.0, 1.0);
    CHECK(t, caic_pid_step(&s, sp, y, sat, out) == CAIC_OK);
    CHECK_CLOSE(t, out[0], 0.1, CTEST_RTOL * 10.0, 1.0);  /* held */
    sp[0] = CAIC_R(-1.0);
    CHECK(t, caic_pid_step(&s, sp, y, sat, out) == CAIC_OK);
    CHECK(t, out[0] < CAIC_R(0.05));  /* shrinking is allowed */
}

static void nonfinite_input_holds_outputs_and_state(ctest *t)
{
    caic_pid_slot buf[4], buf_before[4];
    caic_pid s, before;
    caic_pid_cfg c = cfg_of(CAIC_R(2.0), CAIC_R(1.0), CAIC_R(0.1), CAIC_R(0.02));
    caic_real sp[2] = {CAIC_R(3.0), CAIC_R(4.0)};
    caic_real y[2] = {CAIC_R(1.0), CAIC_R(1.0)};
    caic_real out[2], last[2];
    CHECK(t, caic_pid_init(&s, &c, 2u, buf) == CAIC_OK);
    CHECK(t, caic_pid_step(&s, sp, y, NULL, out) == CAIC_OK);
    last[0] = out[0];
    last[1] = out[1];
    memcpy(&before, &s, sizeof s);
    memcpy(buf_before, buf, sizeof buf);
    y[1] = (caic_real)NAN;
    out[0] = out[1] = CAIC_R(99.0);
    CHECK(t, caic_pid_step(&s, sp, y, NULL, out) == CAIC_ERR_NONFINITE);
    CHECK(t, out[0] == last[0] && out[1] == last[1]);
    y[1] = CAIC_R(1.0);
    sp[0] = (caic_real)INFINITY;
    CHECK(t, caic_pid_step(&s, sp, y, NULL, out) == CAIC_ERR_NONFINITE);
    CHECK(t, memcmp(&s, &before, sizeof s) == 0);
    CHECK(t, memcmp(buf, buf_before, sizeof buf) == 0);
}

static void bank_of_two_equals_two_single_loops(ctest *t)
{
    caic_pid_slot bbuf[4], obuf[2];
    caic_pid bank, one;
    caic_pid_cfg c = cfg_of(CAIC_R(3.0), CAIC_R(2.0), CAIC_R(0.5), CAIC_R(0.02));
    const caic_real sp[2] = {CAIC_R(10.0), CAIC_R(-3.0)};
    caic_real y[2], out[2], o1[1];
    int i, k;
    CHECK(t, caic_pid_init(&bank, &c, 2u, bbuf) == CAIC_OK);
    for (k = 0; k < 20; ++k) {
        y[0] = (caic_real)k * CAIC_R(0.5);
        y[1] = -(caic_real)k * CAIC_R(0.1);
        CHECK(t, caic_pid_step(&bank, sp, y, NULL, out) == CAIC_OK);
    }
    for (i = 0; i < 2; ++i) {
        CHECK(t, caic_pid_init(&one, &c, 1u, obuf) == CAIC_OK);
        for (k = 0; k < 20; ++k) {
            y[0] = (caic_real)k * CAIC_R(0.5);
            y[1] = -(caic_real)k * CAIC_R(0.1);
            CHECK(t, caic_pid_step(&one, sp + i, y + i, NULL, o1) == CAIC_OK);
        }
        CHECK(t, o1[0] == out[i]);
    }
}

static void feedforward_adds_inside_the_limits_and_the_integrator_sees_the_whole_command(ctest *t)
{
    caic_pid_slot buf[2], ref_buf[2];
    caic_pid s, ref;
    caic_pid_cfg c = cfg_of(CAIC_R(2.0), CAIC_R(10.0), CAIC_R(0.0), CAIC_R(0.0));
    caic_real sp[1] = {CAIC_R(5.0)}, y[1] = {CAIC_R(0.0)}, out[1], out_ref[1], ff[1] = {CAIC_R(30.0)};
    caic_real i_ff, i_ref, bad[1] = {(caic_real)NAN};
    int k;
    CHECK(t, caic_pid_init(&s, &c, 1u, buf) == CAIC_OK);
    CHECK(t, caic_pid_init(&ref, &c, 1u, ref_buf) == CAIC_OK);
    CHECK(t, caic_pid_step_ff(&s, sp, y, ff, NULL, out) == CAIC_OK);
    CHECK(t, caic_pid_step(&ref, sp, y, NULL, out_ref) == CAIC_OK);
    CHECK_CLOSE(t, out[0], (double)out_ref[0] + 30.0, CTEST_RTOL, 1.0);   /* ff adds to the PID's output */
    /* held far from the setpoint: with ff = 30 the command saturates at 100 with the integrator
     * 30 lower than without it (the limit applies to the whole command) */
    for (k = 0; k < 400; ++k) {
        CHECK(t, caic_pid_step_ff(&s, sp, y, ff, NULL, out) == CAIC_OK);
        CHECK(t, caic_pid_step(&ref, sp, y, NULL, out_ref) == CAIC_OK);
    }
    CHECK(t, out[0] == c.out_max && out_ref[0] == c.out_max);
    CHECK(t, caic_pid_integrators(&s, &i_ff) == CAIC_OK && caic_pid_integrators(&ref, &i_ref) == CAIC_OK);
    CHECK_CLOSE(t, i_ff, (double)i_ref - 30.0, CTEST_RTOL, 100.0);
    /* ff = NULL is caic_pid_step; a non-finite ff is an input error that holds the outputs */
    CHECK(t, caic_pid_step_ff(&s, sp, y, bad, NULL, out) == CAIC_ERR_NONFINITE);
    CHECK(t, out[0] == c.out_max);
}

const ctest_case pid_cases[] = {
    {"init_rejects_each_bad_field_and_leaves_state", init_rejects_each_bad_field_and_leaves_state},
    {"step_response_matches_hand_computed_case", step_response_matches_hand_computed_case},
    {"first_sample_and_setpoint_steps_do_not_kick_the_derivative", first_sample_and_setpoint_steps_do_not_kick_the_derivative},
    {"output_stays_within_limits", output_stays_within_limits},
    {"integrator_stops_growing_when_saturated_and_recovers", integrator_stops_growing_when_saturated_and_recovers},
    {"external_saturation_flag_blocks_growth_but_allows_shrinking", external_saturation_flag_blocks_growth_but_allows_shrinking},
    {"nonfinite_input_holds_outputs_and_state", nonfinite_input_holds_outputs_and_state},
    {"bank_of_two_equals_two_single_loops", bank_of_two_equals_two_single_loops},
    {"feedforward_adds_inside_the_limits_and_the_integrator_sees_the_whole_command", feedforward_adds_inside_the_limits_and_the_integrator_sees_the_whole_command},
};
const int pid_case_count = (int)(sizeof pid_cases / sizeof pid_cases[0]);
