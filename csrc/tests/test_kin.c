/* Tests of caic_kin: each name says the behaviour it checks. */
#include <math.h>
#include <string.h>

#include "caic/caic_kin.h"
#include "ctest.h"
#include "tests.h"

#define ABS_(x) ((x) < 0 ? -(x) : (x))

static const caic_kin_segment two[2] = {{CAIC_R(0.0335), CAIC_R(0.015), CAIC_R(0.0)},
                                        {CAIC_R(0.030), CAIC_R(0.012), CAIC_R(0.5)}};

static void straight_chain_has_2L_per_run(ctest *t)
{
    caic_kin_chain c;
    const caic_real th[4] = {CAIC_R(0.0), CAIC_R(0.0), CAIC_R(0.0), CAIC_R(0.0)};
    caic_real l[6];
    int i;
    CHECK(t, caic_kin_init(&c, two, 2u) == CAIC_OK);
    CHECK(t, caic_kin_lengths(&c, th, l) == CAIC_OK);
    for (i = 0; i < 3; ++i) {
        CHECK_CLOSE(t, l[i], 2.0 * 0.015, CTEST_RTOL * 10.0, 0.03);
        /* segment 2's cables: 2*L1 in segment 1 (plus the radius change 33.5 -> 30 mm) + 2*L2 */
        CHECK(t, l[3 + i] > CAIC_R(0.054));
    }
}

static void one_segment_tilt_shortens_the_cable_on_the_inside(ctest *t)
{
    caic_kin_chain c;
    const caic_real th[2] = {CAIC_R(0.0), CAIC_R(0.2)};
    caic_real l[3];
    CHECK(t, caic_kin_init(&c, two, 1u) == CAIC_OK);
    CHECK(t, caic_kin_lengths(&c, th, l) == CAIC_OK);
    /* theta2 > 0 rotates the disc about x: its +y side (cable 2 at 120 deg) moves away from the
     * base, its -y side (cable 3 at 240 deg) towards it; cable 1 (on x) changes little */
    CHECK(t, l[1] > CAIC_R(0.03) && l[2] < CAIC_R(0.03));
    CHECK(t, l[1] - CAIC_R(0.03) > CAIC_R(10.0) * (l[0] > CAIC_R(0.03) ? l[0] - CAIC_R(0.03) : CAIC_R(0.03) - l[0]));
}

static void rates_match_finite_differences_of_lengths(ctest *t)
{
    caic_kin_chain c;
    caic_real th[4] = {CAIC_R(0.2), CAIC_R(-0.3), CAIC_R(0.1), CAIC_R(0.25)};
    const caic_real td[4] = {CAIC_R(0.7), CAIC_R(-0.4), CAIC_R(1.1), CAIC_R(0.3)};
    caic_real l[6], ld[6], lp[6], lm[6], thp[4], thm[4];
    const caic_real h = CAIC_R(1e-3);
    int i;
    CHECK(t, caic_kin_init(&c, two, 2u) == CAIC_OK);
    CHECK(t, caic_kin_rates(&c, th, td, l, ld) == CAIC_OK);
    for (i = 0; i < 4; ++i) {
        thp[i] = th[i] + h * td[i];
        thm[i] = th[i] - h * td[i];
    }
    CHECK(t, caic_kin_lengths(&c, thp, lp) == CAIC_OK);
    CHECK(t, caic_kin_lengths(&c, thm, lm) == CAIC_OK);
    for (i = 0; i < 6; ++i) {
#ifdef CAIC_REAL_FLOAT
        CHECK_CLOSE(t, ld[i], (lp[i] - lm[i]) / (2.0f * h), 2e-2, 0.01);
#else
        CHECK_CLOSE(t, ld[i], (lp[i] - lm[i]) / (2.0 * h), 1e-5, 0.01);
#endif
    }
}

static void jacobian_times_rates_equals_rates(ctest *t)
{
    caic_kin_chain c;
    const caic_real th[4] = {CAIC_R(-0.2), CAIC_R(0.3), CAIC_R(0.15), CAIC_R(-0.1)};
    const caic_real td[4] = {CAIC_R(0.3), CAIC_R(0.9), CAIC_R(-0.5), CAIC_R(0.2)};
    caic_real J[24], l[6], ld[6];
    int i, j;
    CHECK(t, caic_kin_init(&c, two, 2u) == CAIC_OK);
    CHECK(t, caic_kin_jacobian(&c, th, J) == CAIC_OK);
    CHECK(t, caic_kin_rates(&c, th, td, l, ld) == CAIC_OK);
    for (i = 0; i < 6; ++i) {
        caic_real s = CAIC_R(0.0);
        for (j = 0; j < 4; ++j) s += J[4 * i + j] * td[j];
        CHECK_CLOSE(t, s, ld[i], CTEST_RTOL * 100.0, 0.01);
    }
    /* segment 1's cables do not depend on segment 2's joints */
    for (i = 0; i < 3; ++i) CHECK(t, J[4 * i + 2] == CAIC_R(0.0) && J[4 * i + 3] == CAIC_R(0.0));
}

/* the one-pass Jacobian against the rates' own path (every disc's velocity) on a longer chain */
static void jacobian_of_a_five_segment_chain_times_rates_equals_rates(ctest *t)
{
    caic_kin_chain c;
    caic_kin_segment five[5];
    caic_real th[10], td[10], J[150], l[15], ld[15];
    int i, j;
    for (j = 0; j < 5; ++j) {
        five[j].R_m = CAIC_R(0.03) + CAIC_R(0.002) * (caic_real)j;
        five[j].L_m = CAIC_R(0.012) + CAIC_R(0.001) * (caic_real)j;
        five[j].phi_rad = CAIC_R(0.21) * (caic_real)j;
    }
    for (j = 0; j < 10; ++j) {
        th[j] = CAIC_R(0.07) * (caic_real)((j * 7) % 9 - 4);
        td[j] = CAIC_R(0.3) * (caic_real)((j * 5) % 7 - 3);
    }
    CHECK(t, caic_kin_init(&c, five, 5u) == CAIC_OK);
    CHECK(t, caic_kin_jacobian(&c, th, J) == CAIC_OK);
    CHECK(t, caic_kin_rates(&c, th, td, l, ld) == CAIC_OK);
    for (i = 0; i < 15; ++i) {
        caic_real s = CAIC_R(0.0);
        for (j = 0; j < 10; ++j) s += J[10 * i + j] * td[j];
        CHECK_CLOSE(t, s, ld[i], CTEST_RTOL * 100.0, 0.01);
        /* a cable of segment i/3 runs through joints 0..i/3 only */
        for (j = 2 * (i / 3 + 1); j < 10; ++j) CHECK(t, J[10 * i + j] == CAIC_R(0.0));
    }
}

/* lengths measured at a pose are fitted back to it from the straight pose in a few steps */
static void the_pose_fit_recovers_the_pose_of_measured_lengths(ctest *t)
{
    static caic_kin_fit_work w;
    caic_kin_chain c;
    const caic_real truth[4] = {CAIC_R(0.12), CAIC_R(-0.08), CAIC_R(-0.05), CAIC_R(0.1)};
    caic_real th[4] = {CAIC_R(0.0), CAIC_R(0.0), CAIC_R(0.0), CAIC_R(0.0)}, l[6], r[6];
    int i;
    CHECK(t, caic_kin_init(&c, two, 2u) == CAIC_OK);
    CHECK(t, caic_kin_lengths(&c, truth, l) == CAIC_OK);
    CHECK(t, caic_kin_fit(&c, l, 6u, th, r, &w) == CAIC_OK);
    for (i = 0; i < 4; ++i) CHECK_CLOSE(t, th[i], truth[i], CTEST_RTOL * 100.0, 0.1);
    for (i = 0; i < 6; ++i) CHECK(t, ABS_(r[i]) < CAIC_R(1e-5) * CAIC_R(0.03));
}

/* a length error no pose can explain (along the null space of J' at the straight pose: all three
 * cables of one segment longer alike) is what the residual keeps; the pose does not move */
static void the_pose_fit_residual_is_the_part_no_pose_explains(ctest *t)
{
    static caic_kin_fit_work w;
    caic_kin_chain c;
    caic_real th[2] = {CAIC_R(0.0), CAIC_R(0.0)}, l[3], r[3];
    int i;
    CHECK(t, caic_kin_init(&c, two, 1u) == CAIC_OK);
    CHECK(t, caic_kin_lengths(&c, th, l) == CAIC_OK);
    for (i = 0; i < 3; ++i) l[i] += CAIC_R(2e-4);
    CHECK(t, caic_kin_fit(&c, l, 1u, th, r, &w) == CAIC_OK);
    for (i = 0; i < 2; ++i) CHECK(t, ABS_(th[i]) < CAIC_R(1e-6));
    for (i = 0; i < 3; ++i) CHECK_CLOSE(t, r[i], 2e-4, CTEST_RTOL * 100.0, 2e-4);
}

static void a_refused_pose_fit_leaves_the_estimate(ctest *t)
{
    static caic_kin_fit_work w;
    caic_kin_chain c;
    caic_real th[2] = {CAIC_R(0.1), CAIC_R(0.2)}, l[3] = {CAIC_R(0.03), CAIC_R(0.03), CAIC_R(0.03)};
    caic_real r[3] = {CAIC_R(7.0), CAIC_R(7.0), CAIC_R(7.0)};
    CHECK(t, caic_kin_init(&c, two, 1u) == CAIC_OK);
    CHECK(t, caic_kin_fit(&c, l, 0u, th, r, &w) == CAIC_ERR_COUNT);
    CHECK(t, caic_kin_fit(&c, l, CAIC_KIN_FIT_MAX_ITER + 1u, th, r, &w) == CAIC_ERR_COUNT);
    l[1] = (caic_real)NAN;
    CHECK(t, caic_kin_fit(&c, l, 1u, th, r, &w) == CAIC_ERR_NONFINITE);
    CHECK(t, caic_kin_fit(&c, l, 1u, th, r, NULL) == CAIC_ERR_NULL);
    CHECK(t, th[0] == CAIC_R(0.1) && th[1] == CAIC_R(0.2) && r[0] == CAIC_R(7.0) && r[2] == CAIC_R(7.0));
}

/* the motion space: dT makes J'(T + dT) = tau and lies in range(J) (P dT = dT), P projects */
static void the_motion_space_change_carries_the_torques_and_lies_in_the_range_of_J(ctest *t)
{
    static caic_kin_fit_work w;
    static caic_real P[36];
    caic_kin_chain c;
    const caic_real th[4] = {CAIC_R(0.1), CAIC_R(-0.2), CAIC_R(0.15), CAIC_R(0.05)};
    const caic_real tau[4] = {CAIC_R(0.5), CAIC_R(-0.3), CAIC_R(0.2), CAIC_R(0.1)};
    const caic_real T[6] = {CAIC_R(100.0), CAIC_R(90.0), CAIC_R(110.0), CAIC_R(60.0), CAIC_R(50.0), CAIC_R(70.0)};
    caic_real J[24], dT[6];
    int i, j;
    CHECK(t, caic_kin_init(&c, two, 2u) == CAIC_OK);
    CHECK(t, caic_kin_jacobian(&c, th, J) == CAIC_OK);
    CHECK(t, caic_kin_motion_space(&c, th, tau, T, dT, P, &w) == CAIC_OK);
    for (j = 0; j < 4; ++j) {
        caic_real v = CAIC_R(0.0);
        for (i = 0; i < 6; ++i) v += J[4 * i + j] * (T[i] + dT[i]);
        CHECK_CLOSE(t, v, tau[j], CTEST_RTOL * 1000.0, 1.0);
    }
    for (i = 0; i < 6; ++i) {
        caic_real v = CAIC_R(0.0);
        for (j = 0; j < 6; ++j) v += P[6 * i + j] * dT[j];
        CHECK_CLOSE(t, v, dT[i], CTEST_RTOL * 1000.0, 10.0);
        for (j = 0; j < 6; ++j) CHECK_CLOSE(t, P[6 * i + j], P[6 * j + i], CTEST_RTOL * 100.0, 1.0);
    }
}

/* upright and straight, the statics ask nothing; a negative mass is refused, nothing written */
static void static_torques_vanish_upright_and_refuse_a_negative_mass(ctest *t)
{
    caic_kin_chain c;
    caic_kin_statics m;
    const caic_real th[4] = {CAIC_R(0.0), CAIC_R(0.0), CAIC_R(0.0), CAIC_R(0.0)};
    caic_real tau[4] = {CAIC_R(7.0), CAIC_R(7.0), CAIC_R(7.0), CAIC_R(7.0)};
    int j;
    memset(&m, 0, sizeof m);
    for (j = 0; j < 2; ++j) {
        m.support_Nm_per_rad[j] = CAIC_R(3.0);
        m.disc_mass_kg[j] = CAIC_R(0.1);
        m.disc_com_m[j] = CAIC_R(0.0025);
        m.cross_mass_kg[j] = CAIC_R(0.005);
    }
    m.gravity_mps2 = CAIC_R(9.81);
    CHECK(t, caic_kin_init(&c, two, 2u) == CAIC_OK);
    CHECK(t, caic_kin_static_torques(&c, &m, th, tau) == CAIC_OK);
    for (j = 0; j < 4; ++j) CHECK(t, ABS_(tau[j]) < CAIC_R(1e-6));
    m.disc_mass_kg[1] = CAIC_R(-0.1);
    tau[0] = CAIC_R(7.0);
    CHECK(t, caic_kin_static_torques(&c, &m, th, tau) == CAIC_ERR_COUNT);
    CHECK(t, tau[0] == CAIC_R(7.0));
}

static void bad_segments_and_nonfinite_angles_are_rejected(ctest *t)
{
    caic_kin_chain c, before;
    caic_kin_segment bad[1] = {{CAIC_R(0.03), CAIC_R(0.015), CAIC_R(0.0)}};
    caic_real th[2] = {CAIC_R(0.0), (caic_real)NAN}, l[3] = {CAIC_R(7.0), CAIC_R(7.0), CAIC_R(7.0)};
    CHECK(t, caic_kin_init(&c, two, 1u) == CAIC_OK);
    memcpy(&before, &c, sizeof c);
    bad[0].R_m = CAIC_R(0.0);
    CHECK(t, caic_kin_init(&c, bad, 1u) == CAIC_ERR_KIN_R);
    bad[0].R_m = CAIC_R(0.03);
    bad[0].L_m = (caic_real)INFINITY;
    CHECK(t, caic_kin_init(&c, bad, 1u) == CAIC_ERR_KIN_L);
    bad[0].L_m = CAIC_R(0.015);
    bad[0].phi_rad = (caic_real)NAN;
    CHECK(t, caic_kin_init(&c, bad, 1u) == CAIC_ERR_KIN_PHI);
    CHECK(t, caic_kin_init(&c, two, 0u) == CAIC_ERR_COUNT);
    CHECK(t, caic_kin_init(&c, two, CAIC_KIN_MAX_SEG + 1u) == CAIC_ERR_COUNT);
    CHECK(t, memcmp(&c, &before, sizeof c) == 0);
    CHECK(t, caic_kin_lengths(&c, th, l) == CAIC_ERR_NONFINITE);
    CHECK(t, l[0] == CAIC_R(7.0));
}

/* found by fuzzing: a chain of absurd size overflowed to infinite lengths and said CAIC_OK */
static void a_chain_whose_lengths_overflow_says_so(ctest *t)
{
    caic_kin_chain c;
    const caic_kin_segment huge[1] = {{CTEST_HUGE, CAIC_R(0.015), CAIC_R(0.0)}};
    const caic_real th[2] = {CAIC_R(0.5), CAIC_R(0.5)}, td[2] = {CAIC_R(1.0), CAIC_R(1.0)};
    caic_real l[3], ld[3], J[6], T[16];
    ctest_fp_expected();   /* the overflow is the point */
    CHECK(t, caic_kin_init(&c, huge, 1u) == CAIC_OK);   /* finite and > 0: a valid, if absurd, R */
    CHECK(t, caic_kin_lengths(&c, th, l) == CAIC_ERR_OVERFLOW);
    CHECK(t, caic_kin_rates(&c, th, td, l, ld) == CAIC_ERR_OVERFLOW);
    CHECK(t, caic_kin_jacobian(&c, th, J) == CAIC_ERR_OVERFLOW);
    CHECK(t, caic_kin_poses(&c, th, T) == CAIC_OK);   /* the frames do not depend on R */
    {   /* the tip segment's rows alone overflow: the block the Jacobian's check reads holds them */
        const caic_kin_segment two_huge[2] = {{CAIC_R(0.0335), CAIC_R(0.015), CAIC_R(0.0)},
                                              {CTEST_HUGE, CAIC_R(0.015), CAIC_R(0.0)}};
        const caic_real th2[4] = {CAIC_R(0.5), CAIC_R(0.5), CAIC_R(0.5), CAIC_R(0.5)};
        caic_real l2[6], J2[24];
        CHECK(t, caic_kin_init(&c, two_huge, 2u) == CAIC_OK);
        CHECK(t, caic_kin_jacobian(&c, th2, J2) == CAIC_ERR_OVERFLOW);
        CHECK(t, caic_kin_lengths_jacobian(&c, th2, l2, J2, NULL) == CAIC_ERR_OVERFLOW);
    }
}

static void disc_poses_are_the_products_of_eq_1(ctest *t)
{
    caic_kin_chain c;
    const caic_real th[4] = {CAIC_R(0.3), CAIC_R(-0.2), CAIC_R(0.1), CAIC_R(0.25)};
    caic_real T[32], e1[16], e2[16], prod[16];
    int i, j, k, seg;
    CHECK(t, caic_kin_init(&c, two, 2u) == CAIC_OK);
    CHECK(t, caic_kin_poses(&c, th, T) == CAIC_OK);
    for (seg = 0; seg < 2; ++seg) {   /* eq. (1) written out for each segment */
        const double s1 = sin((double)th[2 * seg]), c1 = cos((double)th[2 * seg]);
        const double s2 = sin((double)th[2 * seg + 1]), c2 = cos((double)th[2 * seg + 1]);
        const double L = (double)two[seg].L_m;
        const double m[16] = {c1, -s1 * s2, -s1 * c2, -L * s1 * c2, 0, c2, -s2, -L * s2,
                              s1, c1 * s2, c1 * c2, L * c1 * c2 + L, 0, 0, 0, 1};
        for (i = 0; i < 16; ++i) (seg == 0 ? e1 : e2)[i] = (caic_real)m[i];
    }
    for (i = 0; i < 4; ++i) {
        for (j = 0; j < 4; ++j) {
            double acc = 0.0;
            for (k = 0; k < 4; ++k) acc += (double)e1[4 * i + k] * (double)e2[4 * k + j];
            prod[4 * i + j] = (caic_real)acc;
        }
    }
    for (i = 0; i < 16; ++i) {
        CHECK_CLOSE(t, T[i], e1[i], CTEST_RTOL * 10.0, 1.0);
        CHECK_CLOSE(t, T[16 + i], prod[i], CTEST_RTOL * 10.0, 1.0);
    }
    CHECK(t, caic_kin_poses(&c, th, NULL) == CAIC_ERR_NULL);
}

/* a five-segment chain of unequal segments, and a pose that bends every joint */
static void five_segments(caic_kin_segment *five, caic_real *th)
{
    int j;
    for (j = 0; j < 5; ++j) {
        five[j].R_m = CAIC_R(0.03) + CAIC_R(0.002) * (caic_real)j;
        five[j].L_m = CAIC_R(0.012) + CAIC_R(0.001) * (caic_real)j;
        five[j].phi_rad = CAIC_R(0.21) * (caic_real)j;
    }
    for (j = 0; j < 10; ++j) th[j] = CAIC_R(0.07) * (caic_real)((j * 7) % 9 - 4);
}

/* the one-pass lengths (each run in the frame of the disc it leaves) against the runs between the
 * holes placed by the disc frames of eq. (1) multiplied down the chain (caic_kin_poses) */
static void lengths_are_the_runs_between_the_holes_of_the_chained_frames(ctest *t)
{
    caic_kin_chain c;
    caic_kin_segment five[5];
    caic_real th[10], l[15], T[80];
    int s, cab, k, a;
    five_segments(five, th);
    CHECK(t, caic_kin_init(&c, five, 5u) == CAIC_OK);
    CHECK(t, caic_kin_lengths(&c, th, l) == CAIC_OK);
    CHECK(t, caic_kin_poses(&c, th, T) == CAIC_OK);
    for (s = 0; s < 5; ++s) {
        for (cab = 0; cab < 3; ++cab) {
            const double ang = (double)five[s].phi_rad + 2.0943951023931955 * (double)cab;
            double prev[3], len = 0.0;
            prev[0] = (double)five[0].R_m * cos(ang);
            prev[1] = (double)five[0].R_m * sin(ang);
            prev[2] = 0.0;
            for (k = 1; k <= s + 1; ++k) {   /* the hole in disc k, radius R_k, in the base frame */
                const caic_real *m = T + 16 * (k - 1);
                const double x = (double)five[k - 1].R_m * cos(ang), y = (double)five[k - 1].R_m * sin(ang);
                double cur[3], d2 = 0.0;
                for (a = 0; a < 3; ++a) {
                    cur[a] = (double)m[4 * a] * x + (double)m[4 * a + 1] * y + (double)m[4 * a + 3];
                    d2 += (cur[a] - prev[a]) * (cur[a] - prev[a]);
                    prev[a] = cur[a];
                }
                len += sqrt(d2);
            }
            CHECK_CLOSE(t, l[3 * s + cab], len, CTEST_RTOL * 10.0, 0.03);
        }
    }
}

/* every entry of the one-pass Jacobian against central differences of the lengths, joint by joint
 * (the per-joint evaluation of the chain the one pass replaces) */
static void the_one_pass_jacobian_is_the_central_difference_of_the_lengths(ctest *t)
{
    caic_kin_chain c;
    caic_kin_segment five[5];
    caic_real th[10], thp[10], thm[10], J[150], lp[15], lm[15];
#ifdef CAIC_REAL_FLOAT
    const caic_real h = CAIC_R(2e-3);
    const double tol = 2e-2;
#else
    const caic_real h = CAIC_R(1e-5);
    const double tol = 1e-7;
#endif
    int i, j, k;
    five_segments(five, th);
    CHECK(t, caic_kin_init(&c, five, 5u) == CAIC_OK);
    CHECK(t, caic_kin_jacobian(&c, th, J) == CAIC_OK);
    for (j = 0; j < 10; ++j) {
        for (k = 0; k < 10; ++k) thp[k] = thm[k] = th[k];
        thp[j] += h;
        thm[j] -= h;
        CHECK(t, caic_kin_lengths(&c, thp, lp) == CAIC_OK);
        CHECK(t, caic_kin_lengths(&c, thm, lm) == CAIC_OK);
        for (i = 0; i < 15; ++i) {
            /* scale: the largest entries are about R_m = 0.03 m/rad */
            CHECK_CLOSE(t, J[10 * i + j], (lp[i] - lm[i]) / (CAIC_R(2.0) * h), tol, 0.03);
        }
    }
}

/* the per-segment fit: lengths of a known pose of a five-segment chain back to that pose from the
 * straight pose, as the whole fit does; an error along one segment's null direction (its three
 * cables longer alike) stays in that segment's residual and moves no joint */
static void the_segment_fit_recovers_a_known_pose_and_keeps_what_no_pose_explains(ctest *t)
{
    static caic_kin_fit_work w;
    caic_kin_chain c;
    caic_kin_segment five[5];
    caic_real truth[10], th[10], full[10], l[15], r[15];
    int i;
    five_segments(five, truth);
    CHECK(t, caic_kin_init(&c, five, 5u) == CAIC_OK);
    CHECK(t, caic_kin_lengths(&c, truth, l) == CAIC_OK);
    for (i = 0; i < 10; ++i) th[i] = full[i] = CAIC_R(0.0);
    CHECK(t, caic_kin_fit_seg(&c, l, 6u, th, r, &w) == CAIC_OK);
    CHECK(t, caic_kin_fit(&c, l, 6u, full, NULL, &w) == CAIC_OK);
    for (i = 0; i < 10; ++i) {
        CHECK_CLOSE(t, th[i], truth[i], CTEST_RTOL * 100.0, 0.3);
        CHECK_CLOSE(t, th[i], full[i], CTEST_RTOL * 100.0, 0.3);
    }
    for (i = 0; i < 15; ++i) CHECK(t, ABS_(r[i]) < CAIC_R(1e-5) * CAIC_R(0.03));
    /* at the straight pose, segment 3's cables (6, 7, 8) 0.2 mm longer alike */
    for (i = 0; i < 10; ++i) th[i] = CAIC_R(0.0);
    CHECK(t, caic_kin_lengths(&c, th, l) == CAIC_OK);
    for (i = 6; i < 9; ++i) l[i] += CAIC_R(2e-4);
    CHECK(t, caic_kin_fit_seg(&c, l, 1u, th, r, &w) == CAIC_OK);
    for (i = 0; i < 10; ++i) CHECK(t, ABS_(th[i]) < CAIC_R(1e-6));
    for (i = 0; i < 15; ++i) CHECK_CLOSE(t, r[i], (i >= 6 && i < 9) ? 2e-4 : 0.0, CTEST_RTOL * 100.0, 2e-4);
}

static void a_refused_segment_fit_leaves_the_estimate(ctest *t)
{
    static caic_kin_fit_work w;
    caic_kin_chain c;
    caic_real th[2] = {CAIC_R(0.1), CAIC_R(0.2)}, l[3] = {CAIC_R(0.03), CAIC_R(0.03), CAIC_R(0.03)};
    caic_real r[3] = {CAIC_R(7.0), CAIC_R(7.0), CAIC_R(7.0)};
    CHECK(t, caic_kin_init(&c, two, 1u) == CAIC_OK);
    CHECK(t, caic_kin_fit_seg(&c, l, 0u, th, r, &w) == CAIC_ERR_COUNT);
    CHECK(t, caic_kin_fit_seg(&c, l, CAIC_KIN_FIT_MAX_ITER + 1u, th, r, &w) == CAIC_ERR_COUNT);
    CHECK(t, caic_kin_fit_seg(&c, NULL, 1u, th, r, &w) == CAIC_ERR_NULL);
    l[1] = (caic_real)NAN;
    CHECK(t, caic_kin_fit_seg(&c, l, 1u, th, r, &w) == CAIC_ERR_NONFINITE);
    CHECK(t, th[0] == CAIC_R(0.1) && th[1] == CAIC_R(0.2) && r[0] == CAIC_R(7.0) && r[2] == CAIC_R(7.0));
}

/* one pass for lengths and Jacobian gives what the two calls give; and the fits started from that
 * pass (w->e, w->J at theta) give the fits' results bit for bit, for one step and for three */
static void a_fit_given_the_pass_at_its_start_is_the_same_fit_bit_for_bit(ctest *t)
{
    static caic_kin_fit_work w, wg;
    static caic_real J[15 * 10], Jg[15 * 10];
    caic_kin_chain c;
    caic_kin_segment five[5];
    caic_real truth[10], th0[10], th[10], thg[10], l[15], lg[15], lm[15], r[15], rg[15];
    unsigned it, full;
    int i;
    five_segments(five, truth);
    CHECK(t, caic_kin_init(&c, five, 5u) == CAIC_OK);
    CHECK(t, caic_kin_lengths(&c, truth, lm) == CAIC_OK);
    for (i = 0; i < 10; ++i) th0[i] = truth[i] * CAIC_R(0.8) + CAIC_R(0.01);
    CHECK(t, caic_kin_lengths(&c, th0, l) == CAIC_OK);
    CHECK(t, caic_kin_jacobian(&c, th0, J) == CAIC_OK);
    CHECK(t, caic_kin_lengths_jacobian(&c, th0, lg, Jg, NULL) == CAIC_OK);
    CHECK(t, memcmp(l, lg, sizeof l) == 0 && memcmp(J, Jg, sizeof J) == 0);
    CHECK(t, caic_kin_lengths_jacobian(&c, th0, NULL, Jg, NULL) == CAIC_ERR_NULL);
    for (full = 0; full < 2u; ++full) {
        for (it = 1; it <= 3u; it += 2u) {
            memcpy(th, th0, sizeof th);
            memcpy(thg, th0, sizeof thg);
            CHECK(t, (full ? caic_kin_fit(&c, lm, it, th, r, &w) : caic_kin_fit_seg(&c, lm, it, th, r, &w)) == CAIC_OK);
            CHECK(t, caic_kin_lengths_jacobian(&c, thg, wg.e, wg.J, wg.sc) == CAIC_OK);
            CHECK(t, (full ? caic_kin_fit_given(&c, lm, it, thg, rg, &wg)
                           : caic_kin_fit_seg_given(&c, lm, it, thg, rg, &wg)) == CAIC_OK);
            CHECK(t, memcmp(th, thg, sizeof th) == 0 && memcmp(r, rg, sizeof r) == 0);
            if (it == 1u) CHECK(t, memcmp(w.sc, wg.sc, 20u * sizeof w.sc[0]) == 0);   /* both at th0 */
        }
    }
}

/* the statics and the holes' bends from the sines and cosines a pass formed (the fit's, at the pose
 * it started from) are those formed afresh, bit for bit */
static void the_torques_and_bends_from_a_pass_s_sines_are_the_same_bit_for_bit(ctest *t)
{
    static caic_kin_fit_work w;
    caic_kin_chain c;
    caic_kin_segment five[5];
    caic_kin_statics m;
    caic_real th[10], th0[10], l[15], tau[10], tau_sc[10], T[80], bend[15], bend_sc[15];
    int i;
    five_segments(five, th);
    memset(&m, 0, sizeof m);
    m.gravity_mps2 = CAIC_R(9.81);
    for (i = 0; i < 5; ++i) {
        m.support_Nm_per_rad[i] = CAIC_R(2.0) + (caic_real)i;
        m.disc_mass_kg[i] = CAIC_R(0.1);
        m.disc_com_m[i] = CAIC_R(0.005);
        m.cross_mass_kg[i] = CAIC_R(0.01);
    }
    CHECK(t, caic_kin_init(&c, five, 5u) == CAIC_OK);
    CHECK(t, caic_kin_lengths(&c, th, l) == CAIC_OK);
    for (i = 0; i < 10; ++i) th0[i] = th[i] * CAIC_R(0.9);
    memcpy(w.theta, th0, sizeof th0);
    CHECK(t, caic_kin_fit(&c, l, 1u, w.theta, NULL, &w) == CAIC_OK);   /* its pass at th0 */
    CHECK(t, caic_kin_static_torques(&c, &m, th0, tau) == CAIC_OK);
    CHECK(t, caic_kin_static_torques_sc(&c, &m, th0, w.sc, tau_sc) == CAIC_OK);
    CHECK(t, memcmp(tau, tau_sc, sizeof tau) == 0);
    CHECK(t, caic_kin_hole_bends(&c, th0, T, bend) == CAIC_OK);
    CHECK(t, caic_kin_hole_bends_sc(&c, th0, w.sc, T, bend_sc) == CAIC_OK);
    CHECK(t, memcmp(bend, bend_sc, sizeof bend) == 0);
    CHECK(t, caic_kin_static_torques_sc(&c, &m, th0, NULL, tau_sc) == CAIC_ERR_NULL);
    CHECK(t, caic_kin_hole_bends_sc(&c, th0, NULL, T, bend_sc) == CAIC_ERR_NULL);
}

const ctest_case kin_cases[] = {
    {"the_torques_and_bends_from_a_pass_s_sines_are_the_same_bit_for_bit", the_torques_and_bends_from_a_pass_s_sines_are_the_same_bit_for_bit},
    {"a_fit_given_the_pass_at_its_start_is_the_same_fit_bit_for_bit", a_fit_given_the_pass_at_its_start_is_the_same_fit_bit_for_bit},
    {"lengths_are_the_runs_between_the_holes_of_the_chained_frames", lengths_are_the_runs_between_the_holes_of_the_chained_frames},
    {"the_one_pass_jacobian_is_the_central_difference_of_the_lengths", the_one_pass_jacobian_is_the_central_difference_of_the_lengths},
    {"the_segment_fit_recovers_a_known_pose_and_keeps_what_no_pose_explains", the_segment_fit_recovers_a_known_pose_and_keeps_what_no_pose_explains},
    {"a_refused_segment_fit_leaves_the_estimate", a_refused_segment_fit_leaves_the_estimate},
    {"straight_chain_has_2L_per_run", straight_chain_has_2L_per_run},
    {"one_segment_tilt_shortens_the_cable_on_the_inside", one_segment_tilt_shortens_the_cable_on_the_inside},
    {"rates_match_finite_differences_of_lengths", rates_match_finite_differences_of_lengths},
    {"jacobian_times_rates_equals_rates", jacobian_times_rates_equals_rates},
    {"jacobian_of_a_five_segment_chain_times_rates_equals_rates", jacobian_of_a_five_segment_chain_times_rates_equals_rates},
    {"the_pose_fit_recovers_the_pose_of_measured_lengths", the_pose_fit_recovers_the_pose_of_measured_lengths},
    {"the_pose_fit_residual_is_the_part_no_pose_explains", the_pose_fit_residual_is_the_part_no_pose_explains},
    {"a_refused_pose_fit_leaves_the_estimate", a_refused_pose_fit_leaves_the_estimate},
    {"the_motion_space_change_carries_the_torques_and_lies_in_the_range_of_J", the_motion_space_change_carries_the_torques_and_lies_in_the_range_of_J},
    {"static_torques_vanish_upright_and_refuse_a_negative_mass", static_torques_vanish_upright_and_refuse_a_negative_mass},
    {"bad_segments_and_nonfinite_angles_are_rejected", bad_segments_and_nonfinite_angles_are_rejected},
    {"disc_poses_are_the_products_of_eq_1", disc_poses_are_the_products_of_eq_1},
    {"a_chain_whose_lengths_overflow_says_so", a_chain_whose_lengths_overflow_says_so},
};
const int kin_case_count = (int)(sizeof kin_cases / sizeof kin_cases[0]);
