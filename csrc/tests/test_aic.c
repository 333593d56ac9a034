/* Tests of caic_aic: each name says the behaviour it checks. */
#include <string.h>

#include "caic/caic_aic.h"
#include "ctest.h"
#include "golden_aic.h"
#include "tests.h"

#ifdef CAIC_REAL_FLOAT
#define OVERFLOWING CAIC_R(1e12)
#else
#define OVERFLOWING CAIC_R(1e90)
#endif

static caic_aic_cfg golden_cfg(void)
{
    caic_aic_cfg c;
    c.k = GOLDEN_K;
    c.Kbar = GOLDEN_KBAR;
    c.Dbar = GOLDEN_DBAR;
    c.gamma1 = GOLDEN_GAMMA1;
    c.gamma2 = GOLDEN_GAMMA2;
    c.dt_s = GOLDEN_DT;
    return c;
}

static void init_rejects_each_bad_field_and_leaves_state(ctest *t)
{
    caic_aic_slot buf[2];
    caic_aic s, before;
    const caic_real w0[4] = {CAIC_R(1.0), CAIC_R(2.0), CAIC_R(3.0), CAIC_R(4.0)};
    caic_real bad_w0[4] = {CAIC_R(0.0), CAIC_R(0.0), CAIC_R(0.0), CAIC_R(0.0)};
    caic_aic_cfg c = golden_cfg();
    const caic_real nan = (caic_real)NAN;
    CHECK(t, caic_aic_init(&s, &c, 1u, buf, w0) == CAIC_OK);
    memcpy(&before, &s, sizeof s);
#define REJECT(field, value, status)                                   \
    do {                                                               \
        caic_aic_cfg b = c;                                            \
        b.field = value;                                               \
        CHECK(t, caic_aic_init(&s, &b, 1u, buf, w0) == (status));      \
        CHECK(t, memcmp(&s, &before, sizeof s) == 0);                  \
    } while (0)
    REJECT(k, CAIC_R(-0.1), CAIC_ERR_AIC_K);
    REJECT(k, nan, CAIC_ERR_AIC_K);
    REJECT(Kbar, CAIC_R(0.0), CAIC_ERR_AIC_KBAR);
    REJECT(Kbar, (caic_real)INFINITY, CAIC_ERR_AIC_KBAR);
    REJECT(Dbar, CAIC_R(-1.0), CAIC_ERR_AIC_DBAR);
    REJECT(gamma1, CAIC_R(0.0), CAIC_ERR_AIC_GAMMA1);
    REJECT(gamma2, nan, CAIC_ERR_AIC_GAMMA2);
    REJECT(dt_s, CAIC_R(0.0), CAIC_ERR_DT);
    REJECT(dt_s, (caic_real)INFINITY, CAIC_ERR_DT);
#undef REJECT
    CHECK(t, caic_aic_init(&s, &c, 0u, buf, w0) == CAIC_ERR_COUNT);
    bad_w0[3] = nan;
    CHECK(t, caic_aic_init(&s, &c, 1u, buf, bad_w0) == CAIC_ERR_AIC_W0);
    CHECK(t, caic_aic_reset(&s, bad_w0) == CAIC_ERR_AIC_W0);
    CHECK(t, caic_aic_init(NULL, &c, 1u, buf, w0) == CAIC_ERR_NULL);
    CHECK(t, memcmp(&s, &before, sizeof s) == 0);
    CHECK(t, caic_aic_estimate(&s, 0u)[3] == CAIC_R(4.0));
    CHECK(t, caic_aic_estimate(&s, 1u) == NULL);
}

static void law_matches_numpy_reference(ctest *t)
{
    caic_aic_slot buf[2 * GOLDEN_LAW_N];
    caic_aic s;
    caic_real u[GOLDEN_LAW_N], wdot[4 * GOLDEN_LAW_N];
    caic_aic_cfg c = golden_cfg();
    int i;
    CHECK(t, caic_aic_init(&s, &c, GOLDEN_LAW_N, buf, golden_law_w) == CAIC_OK);
    CHECK(t, caic_aic_law(&s, golden_law_x1, golden_law_x2, u, wdot) == CAIC_OK);
    for (i = 0; i < GOLDEN_LAW_N; ++i) {
        int j;
        CHECK_CLOSE(t, u[i], golden_law_u[i], CTEST_RTOL, 1.0);
        for (j = 0; j < 4; ++j) {
            CHECK_CLOSE(t, wdot[4 * i + j], golden_law_wdot[4 * i + j], CTEST_RTOL, 10.0);
        }
    }
}

static void step_sequence_matches_numpy_reference(ctest *t)
{
    caic_aic_slot buf[6];
    caic_aic s;
    caic_real w0[12], u[3];
    caic_aic_cfg c = golden_cfg();
    int i, k;
    for (i = 0; i < 12; ++i) {
        w0[i] = golden_step_w0[i % 4];
    }
    CHECK(t, caic_aic_init(&s, &c, 3u, buf, w0) == CAIC_OK);
    for (k = 0; k < GOLDEN_STEPS; ++k) {
        CHECK(t, caic_aic_step(&s, golden_step_x1 + 3 * k, golden_step_x2 + 3 * k, u) == CAIC_OK);
        for (i = 0; i < 3; ++i) {
            int j;
            CHECK_CLOSE(t, u[i], golden_step_u[3 * k + i], CTEST_RTOL, 1.0);
            for (j = 0; j < 4; ++j) {
                CHECK_CLOSE(t, caic_aic_estimate(&s, (size_t)i)[j],
                            golden_step_w[12 * k + 4 * i + j], CTEST_RTOL, 10.0);
            }
        }
    }
}

static void law_is_zero_at_rest_with_zero_estimate(ctest *t)
{
    caic_aic_slot buf[2];
    caic_aic s;
    const caic_real w0[4] = {CAIC_R(0.0), CAIC_R(0.0), CAIC_R(0.0), CAIC_R(0.0)};
    const caic_real x[1] = {CAIC_R(0.0)};
    caic_real u[1] = {CAIC_R(9.0)}, wd[4] = {CAIC_R(9.0), CAIC_R(9.0), CAIC_R(9.0), CAIC_R(9.0)};
    caic_aic_cfg c = golden_cfg();
    CHECK(t, caic_aic_init(&s, &c, 1u, buf, w0) == CAIC_OK);
    CHECK(t, caic_aic_law(&s, x, x, u, wd) == CAIC_OK);
    CHECK(t, u[0] == CAIC_R(0.0));
    CHECK(t, wd[0] == CAIC_R(0.0) && wd[1] == CAIC_R(0.0) && wd[2] == CAIC_R(0.0) &&
                 wd[3] == CAIC_R(0.0));
}

/* RK4 of dw/dt = law(x, w) with x held, using only the public law and reset */
static void integrate_held(ctest *t, caic_aic *s, const caic_real *x1, const caic_real *x2, caic_real t_end,
                           int steps, caic_real *w)
{
    caic_real h = t_end / (caic_real)steps;
    caic_real u[1], k1[4], k2[4], k3[4], k4[4], y[4];
    int i, j;
    for (i = 0; i < steps; ++i) {
        CHECK(t, CAIC_OK == caic_aic_reset(s, w));
        CHECK(t, CAIC_OK == caic_aic_law(s, x1, x2, u, k1));
        for (j = 0; j < 4; ++j) y[j] = w[j] + CAIC_R(0.5) * h * k1[j];
        CHECK(t, CAIC_OK == caic_aic_reset(s, y));
        CHECK(t, CAIC_OK == caic_aic_law(s, x1, x2, u, k2));
        for (j = 0; j < 4; ++j) y[j] = w[j] + CAIC_R(0.5) * h * k2[j];
        CHECK(t, CAIC_OK == caic_aic_reset(s, y));
        CHECK(t, CAIC_OK == caic_aic_law(s, x1, x2, u, k3));
        for (j = 0; j < 4; ++j) y[j] = w[j] + h * k3[j];
        CHECK(t, CAIC_OK == caic_aic_reset(s, y));
        CHECK(t, CAIC_OK == caic_aic_law(s, x1, x2, u, k4));
        for (j = 0; j < 4; ++j) {
            w[j] += h / CAIC_R(6.0) * (k1[j] + CAIC_R(2.0) * k2[j] + CAIC_R(2.0) * k3[j] + k4[j]);
        }
    }
}

static void step_is_exact_for_held_measurements(ctest *t)
{
    caic_aic_slot buf[2];
    caic_aic s;
    const caic_real w0[4] = {CAIC_R(0.3), CAIC_R(-0.2), CAIC_R(0.1), CAIC_R(5.0)};
    const caic_real x1[1] = {CAIC_R(0.02)}, x2[1] = {CAIC_R(-0.15)};
    caic_real u[1], w[4];
    caic_aic_cfg c = golden_cfg();
    int k, j;
    CHECK(t, caic_aic_init(&s, &c, 1u, buf, w0) == CAIC_OK);
    for (k = 0; k < 11; ++k) {
        CHECK(t, caic_aic_step(&s, x1, x2, u) == CAIC_OK);  /* first step only primes */
    }
    for (j = 0; j < 4; ++j) w[j] = w0[j];
    {
        caic_aic ref;
        caic_aic_slot rbuf[2];
        CHECK(t, caic_aic_init(&ref, &c, 1u, rbuf, w0) == CAIC_OK);
        integrate_held(t, &ref, x1, x2, CAIC_R(10.0) * c.dt_s, 200, w);
    }
    for (j = 0; j < 4; ++j) {
        CHECK_CLOSE(t, caic_aic_estimate(&s, 0u)[j], w[j], CTEST_RTOL * 10.0, 1.0);
    }
}

static void first_step_after_reset_keeps_the_estimate(ctest *t)
{
    caic_aic_slot buf[2];
    caic_aic s;
    const caic_real w0[4] = {CAIC_R(1.0), CAIC_R(2.0), CAIC_R(3.0), CAIC_R(4.0)};
    const caic_real x1[1] = {CAIC_R(0.02)}, x2[1] = {CAIC_R(0.1)};
    caic_real u[1], u_law[1];
    caic_aic_cfg c = golden_cfg();
    int j;
    CHECK(t, caic_aic_init(&s, &c, 1u, buf, w0) == CAIC_OK);
    CHECK(t, caic_aic_step(&s, x1, x2, u) == CAIC_OK);
    CHECK(t, caic_aic_step(&s, x1, x2, u) == CAIC_OK);
    CHECK(t, caic_aic_estimate(&s, 0u)[0] != w0[0]);
    CHECK(t, caic_aic_reset(&s, w0) == CAIC_OK);
    CHECK(t, caic_aic_law(&s, x1, x2, u_law, NULL) == CAIC_OK);
    CHECK(t, caic_aic_step(&s, x1, x2, u) == CAIC_OK);
    for (j = 0; j < 4; ++j) CHECK(t, caic_aic_estimate(&s, 0u)[j] == w0[j]);
    CHECK(t, u[0] == u_law[0]);
}

static void nonfinite_input_is_rejected_with_state_untouched(ctest *t)
{
    caic_aic_slot buf[4], buf_before[4];
    caic_aic s, before;
    const caic_real w0[8] = {CAIC_R(0.1), CAIC_R(0.2), CAIC_R(0.3), CAIC_R(4.0),
                             CAIC_R(0.1), CAIC_R(0.2), CAIC_R(0.3), CAIC_R(4.0)};
    caic_real x1[2] = {CAIC_R(0.01), CAIC_R(0.01)}, x2[2] = {CAIC_R(0.1), CAIC_R(0.1)};
    caic_real u[2] = {CAIC_R(7.0), CAIC_R(7.0)}, wd[8];
    caic_aic_cfg c = golden_cfg();
    CHECK(t, caic_aic_init(&s, &c, 2u, buf, w0) == CAIC_OK);
    CHECK(t, caic_aic_step(&s, x1, x2, u) == CAIC_OK);
    u[0] = u[1] = CAIC_R(7.0);
    memcpy(&before, &s, sizeof s);
    memcpy(buf_before, buf, sizeof buf);
    x2[1] = (caic_real)NAN;
    CHECK(t, caic_aic_step(&s, x1, x2, u) == CAIC_ERR_NONFINITE);
    CHECK(t, caic_aic_law(&s, x1, x2, u, wd) == CAIC_ERR_NONFINITE);
    x2[1] = CAIC_R(0.1);
    x1[0] = (caic_real)INFINITY;
    CHECK(t, caic_aic_step(&s, x1, x2, u) == CAIC_ERR_NONFINITE);
    CHECK(t, memcmp(&s, &before, sizeof s) == 0);
    CHECK(t, memcmp(buf, buf_before, sizeof buf) == 0);
    CHECK(t, u[0] == CAIC_R(7.0) && u[1] == CAIC_R(7.0));
}

static void overflowing_result_is_rejected_with_state_untouched(ctest *t)
{
    caic_aic_slot buf[4], buf_before[4];
    caic_aic s, before;
    const caic_real w0[8] = {CAIC_R(0.0)};
    caic_real x1[2] = {CAIC_R(0.01), CAIC_R(0.01)}, x2[2] = {CAIC_R(0.1), OVERFLOWING};
    caic_real u[2];
    caic_aic_cfg c = golden_cfg();
    ctest_fp_expected();   /* the overflow is the point */
    CHECK(t, caic_aic_init(&s, &c, 2u, buf, w0) == CAIC_OK);
    memcpy(&before, &s, sizeof s);
    memcpy(buf_before, buf, sizeof buf);
    u[0] = u[1] = CAIC_R(7.0);
    CHECK(t, caic_aic_step(&s, x1, x2, u) == CAIC_ERR_OVERFLOW);
    CHECK(t, memcmp(&s, &before, sizeof s) == 0);
    CHECK(t, caic_aic_estimate(&s, 1u)[3] == CAIC_R(0.0));
    CHECK(t, u[0] == CAIC_R(0.0) && u[1] == CAIC_R(0.0)); /* no step yet: the outputs are zero */
    CHECK(t, caic_aic_law(&s, x1, x2, u, NULL) == CAIC_ERR_OVERFLOW);  /* the law writes nothing */
    CHECK(t, u[0] == CAIC_R(0.0) && u[1] == CAIC_R(0.0));
    {   /* after a good step, an overflowing one puts back that step's outputs */
        caic_real good[2], x2_ok[2] = {CAIC_R(0.1), CAIC_R(0.1)};
        CHECK(t, caic_aic_step(&s, x1, x2_ok, good) == CAIC_OK);
        u[0] = good[0];
        u[1] = good[1];
        CHECK(t, caic_aic_step(&s, x1, x2, u) == CAIC_ERR_OVERFLOW);
        CHECK(t, u[0] == good[0] && u[1] == good[1]);
    }
}

static void a_staged_step_changes_nothing_until_it_is_committed(ctest *t)
{
    caic_aic_slot buf[4], ref_buf[4];
    caic_aic s, ref;
    caic_real w0[8], x1[2] = {CAIC_R(0.01), CAIC_R(-0.02)}, x2[2] = {CAIC_R(0.1), CAIC_R(0.05)};
    caic_real u[2], ur[2], w[8], wr[8];
    caic_aic_cfg c = golden_cfg();
    int i;
    for (i = 0; i < 8; ++i) w0[i] = golden_step_w0[i % 4];
    CHECK(t, caic_aic_init(&s, &c, 2u, buf, w0) == CAIC_OK);
    CHECK(t, caic_aic_init(&ref, &c, 2u, ref_buf, w0) == CAIC_OK);
    CHECK(t, caic_aic_commit(&s) == CAIC_ERR_STATE);          /* nothing staged yet */
    CHECK(t, caic_aic_step(&s, x1, x2, u) == CAIC_OK);
    CHECK(t, caic_aic_step(&ref, x1, x2, ur) == CAIC_OK);
    x1[0] = CAIC_R(0.03);
    CHECK(t, caic_aic_stage(&s, x1, x2, u) == CAIC_OK);        /* staged, then dropped */
    CHECK(t, caic_aic_estimates(&s, w) == CAIC_OK && caic_aic_estimates(&ref, wr) == CAIC_OK);
    CHECK(t, memcmp(w, wr, sizeof w) == 0);
    x1[0] = CAIC_R(0.01);
    CHECK(t, caic_aic_stage(&s, x1, x2, u) == CAIC_OK);        /* staged again over it, committed */
    CHECK(t, caic_aic_commit(&s) == CAIC_OK);
    CHECK(t, caic_aic_commit(&s) == CAIC_ERR_STATE);           /* once */
    CHECK(t, caic_aic_step(&ref, x1, x2, ur) == CAIC_OK);
    CHECK(t, u[0] == ur[0] && u[1] == ur[1]);
    CHECK(t, caic_aic_estimates(&s, w) == CAIC_OK && caic_aic_estimates(&ref, wr) == CAIC_OK);
    CHECK(t, memcmp(w, wr, sizeof w) == 0);
}

static void law_at_equals_the_law_at_the_current_estimate(ctest *t)
{
    caic_aic_slot buf[6];
    caic_aic s;
    caic_real w0[12], w[12], u[3], ua[3], wd[12], wda[12], bad[12];
    caic_aic_cfg c = golden_cfg();
    int i;
    for (i = 0; i < 12; ++i) w0[i] = golden_step_w0[i % 4] + CAIC_R(0.1) * (caic_real)i;
    CHECK(t, caic_aic_init(&s, &c, 3u, buf, w0) == CAIC_OK);
    CHECK(t, caic_aic_step(&s, golden_step_x1, golden_step_x2, u) == CAIC_OK);
    CHECK(t, caic_aic_step(&s, golden_step_x1 + 3, golden_step_x2 + 3, u) == CAIC_OK);
    CHECK(t, caic_aic_estimates(&s, w) == CAIC_OK);
    CHECK(t, caic_aic_law(&s, golden_step_x1, golden_step_x2, u, wd) == CAIC_OK);
    CHECK(t, caic_aic_law_at(&c, 3u, w, golden_step_x1, golden_step_x2, ua, wda) == CAIC_OK);
    CHECK(t, memcmp(u, ua, sizeof u) == 0 && memcmp(wd, wda, sizeof wd) == 0);
    memcpy(bad, w, sizeof w);
    bad[5] = (caic_real)NAN;
    ua[0] = CAIC_R(7.0);
    CHECK(t, caic_aic_law_at(&c, 3u, bad, golden_step_x1, golden_step_x2, ua, NULL) == CAIC_ERR_NONFINITE);
    CHECK(t, caic_aic_law_at(&c, 0u, w, golden_step_x1, golden_step_x2, ua, NULL) == CAIC_ERR_COUNT);
    c.Kbar = CAIC_R(0.0);
    CHECK(t, caic_aic_law_at(&c, 3u, w, golden_step_x1, golden_step_x2, ua, NULL) == CAIC_ERR_AIC_KBAR);
    CHECK(t, ua[0] == CAIC_R(7.0));
}

static void bank_of_three_equals_three_single_actuators(ctest *t)
{
    caic_aic_slot bank_buf[6], one_buf[2];
    caic_aic bank, one;
    caic_real w0[12], u[3], u1[1];
    caic_aic_cfg c = golden_cfg();
    int i, k, j;
    for (i = 0; i < 12; ++i) w0[i] = golden_step_w0[i % 4];
    CHECK(t, caic_aic_init(&bank, &c, 3u, bank_buf, w0) == CAIC_OK);
    for (k = 0; k < GOLDEN_STEPS; ++k) {
        CHECK(t, caic_aic_step(&bank, golden_step_x1 + 3 * k, golden_step_x2 + 3 * k, u) == CAIC_OK);
    }
    for (i = 0; i < 3; ++i) {
        CHECK(t, caic_aic_init(&one, &c, 1u, one_buf, golden_step_w0) == CAIC_OK);
        for (k = 0; k < GOLDEN_STEPS; ++k) {
            CHECK(t, caic_aic_step(&one, golden_step_x1 + 3 * k + i, golden_step_x2 + 3 * k + i, u1)
                         == CAIC_OK);
        }
        CHECK(t, u1[0] == u[i]);
        for (j = 0; j < 4; ++j) CHECK(t, caic_aic_estimate(&one, 0u)[j] == caic_aic_estimate(&bank, (size_t)i)[j]);
    }
}

const ctest_case aic_cases[] = {
    {"init_rejects_each_bad_field_and_leaves_state", init_rejects_each_bad_field_and_leaves_state},
    {"law_matches_numpy_reference", law_matches_numpy_reference},
    {"step_sequence_matches_numpy_reference", step_sequence_matches_numpy_reference},
    {"law_is_zero_at_rest_with_zero_estimate", law_is_zero_at_rest_with_zero_estimate},
    {"step_is_exact_for_held_measurements", step_is_exact_for_held_measurements},
    {"first_step_after_reset_keeps_the_estimate", first_step_after_reset_keeps_the_estimate},
    {"nonfinite_input_is_rejected_with_state_untouched", nonfinite_input_is_rejected_with_state_untouched},
    {"overflowing_result_is_rejected_with_state_untouched", overflowing_result_is_rejected_with_state_untouched},
    {"bank_of_three_equals_three_single_actuators", bank_of_three_equals_three_single_actuators},
    {"a_staged_step_changes_nothing_until_it_is_committed", a_staged_step_changes_nothing_until_it_is_committed},
    {"law_at_equals_the_law_at_the_current_estimate", law_at_equals_the_law_at_the_current_estimate},
};
const int aic_case_count = (int)(sizeof aic_cases / sizeof aic_cases[0]);
