/* Chain cable kinematics; see caic_kin.h for the geometry and conventions. */
#include "caic/caic_kin.h"

/* the topology (caic_kin.h): cables and joints per segment */
#define CPS ((size_t)CAIC_KIN_CABLES_PER_SEG)
#define JPS ((size_t)CAIC_KIN_JOINTS_PER_SEG)

#define TWO_PI_3 CAIC_R(2.0943951023931955)
#define SIN_2PI_3 CAIC_R(0.86602540378443865) /* sin(2 pi/3) = sqrt(3)/2; cos(2 pi/3) = -1/2 */
#define HALF CAIC_R(0.5)

typedef struct {
    caic_real o[3];    /* origin in the base frame */
    caic_real r[3][3]; /* rotation to the base frame (columns: the disc's axes) */
    caic_real c1, s1;  /* cos and sin of the joint's theta1 below this disc (disc 0: unused) */
} disc_frame;

/* Frames of discs 0..n_seg (sc: the joints' sines and cosines at th, or NULL). Each rotation is the parent's times eq. (1)'s q, the product written
 * out row by row (q[1][0] = 0: its term left out, which can change only the sign of a zero). */
static void chain_frames(const caic_kin_chain *c, const caic_real *th, const caic_real *sc, disc_frame *f)
{
    size_t j;
    int a, b;
    for (a = 0; a < 3; ++a) {
        f[0].o[a] = CAIC_R(0.0);
        for (b = 0; b < 3; ++b) f[0].r[a][b] = a == b ? CAIC_R(1.0) : CAIC_R(0.0);
    }
    for (j = 0; j < c->n_seg; ++j) {
        const caic_real L = c->seg[j].L_m;
        const caic_real s1 = sc != NULL ? sc[4u * j] : CAIC_SIN(th[2 * j]);
        const caic_real c1 = sc != NULL ? sc[4u * j + 1u] : CAIC_COS(th[2 * j]);
        const caic_real s2 = sc != NULL ? sc[4u * j + 2u] : CAIC_SIN(th[2 * j + 1]);
        const caic_real c2 = sc != NULL ? sc[4u * j + 3u] : CAIC_COS(th[2 * j + 1]);
        /* the rotation of eq. (1), in the parent frame */
        const caic_real q[3][3] = {{c1, -s1 * s2, -s1 * c2}, {CAIC_R(0.0), c2, -s2}, {s1, c1 * s2, c1 * c2}};
        const disc_frame *p = &f[j];
        disc_frame *d = &f[j + 1];
        d->c1 = c1;
        d->s1 = s1;
        for (a = 0; a < 3; ++a) {
            const caic_real p0 = p->r[a][0], p1 = p->r[a][1], p2 = p->r[a][2];
            const caic_real r2 = p0 * q[0][2] + p1 * q[1][2] + p2 * q[2][2];
            d->r[a][0] = p0 * q[0][0] + p2 * q[2][0];
            d->r[a][1] = p0 * q[0][1] + p1 * q[1][1] + p2 * q[2][1];
            d->r[a][2] = r2;
            d->o[a] = (p->o[a] + L * p2) + L * r2;   /* through the joint centre */
        }
    }
}

/* 1 when every one of v[0..n) is finite (caic_nonfinite summed) */
static int all_finite(const caic_real *v, size_t n)
{
    size_t i;
    caic_real z = CAIC_R(0.0);
    for (i = 0; i < n; ++i) z += caic_nonfinite(v[i]);
    return z == CAIC_R(0.0);
}

static caic_status check_chain(const caic_kin_chain *c, const caic_real *v, size_t n)
{
    if (c == NULL || v == NULL) {
        return CAIC_ERR_NULL;
    }
    return all_finite(v, n) ? CAIC_OK : CAIC_ERR_NONFINITE;
}

/* CAIC_ERR_OVERFLOW when finite inputs gave a non-finite output (a chain of absurd size) */
static caic_status finite_out(const caic_real *v, size_t n)
{
    return all_finite(v, n) ? CAIC_OK : CAIC_ERR_OVERFLOW;
}

/* finite_out of a Jacobian of n segments: its rows' columns past 2 (i/3 + 1) are zeros the pass
 * wrote, finite by construction, so only the block lower triangle is read */
static caic_status finite_jacobian(const caic_real *J, size_t n)
{
    caic_real z = CAIC_R(0.0);
    size_t i, j;
    for (i = 0; i < CPS * n; ++i) {
        for (j = 0; j < JPS * (i / CPS + 1u); ++j) z += caic_nonfinite(J[i * JPS * n + j]);
    }
    return z == CAIC_R(0.0) ? CAIC_OK : CAIC_ERR_OVERFLOW;
}

/* Every cable run in the frame of the disc it leaves, one pass: the run of a cable at angle
 * (ca, sa) from disc t to disc t + 1 (joint t between them) is d = h + q (Rc ca, Rc sa, L) -
 * (Rp ca, Rp sa, 0) with h = (0, 0, L), q the joint's rotation of eq. (1), Rp and Rc the hole radii
 * in the two discs: its length depends on that joint's two angles alone (a rotation of the
 * whole frame keeps it), so no product of rotations down the chain is needed. The same d gives
 * the run's partials in closed form, d d/d theta1 = (-(d_z - L), 0, x) and d d/d theta2 =
 * (-s1 y, -(s2 Rc sa + c2 L), c1 y) with (x, y) the first two components of h + q(..) less h,
 * so J[i][2t + q] = d . (d d/d theta_q) / |d|: only the run that crosses joint t moves under it.
 * Joint by joint from the base: joint t's sines, cosines and their products with L (each formed
 * once, as the per-run expression would form it: the same roundings) stay in registers while every
 * cable that crosses it (those of segments t..n-1, directions from init) adds its run, so each
 * cable's length and rate sum their runs from the base as before. Lengths l (NULL: not wanted),
 * rates ldot from td (both NULL: not wanted) and the Jacobian J (row-major (3 n_seg) x (2 n_seg),
 * NULL: not wanted) for 4 sines and cosines a joint and about 35 operations a run. */
typedef struct {
    caic_real s1, c1, s2, c2, s1s2, c1s2, s1c2L, c1c2L, s2L, c2L; /* joint t's trig, with L */
    caic_real L, Rc, Rp;                                          /* its half-length, hole radii */
} joint_k;

static inline void joint_of(const caic_kin_chain *c, const caic_real *th, size_t t, joint_k *k)
{
    k->s1 = CAIC_SIN(th[JPS * t]);
    k->c1 = CAIC_COS(th[JPS * t]);
    k->s2 = CAIC_SIN(th[JPS * t + 1u]);
    k->c2 = CAIC_COS(th[JPS * t + 1u]);
    k->L = c->seg[t].L_m;
    k->Rc = c->seg[t].R_m;
    k->Rp = c->seg[t == 0u ? 0u : t - 1u].R_m;
    k->s1s2 = k->s1 * k->s2;
    k->c1s2 = k->c1 * k->s2;
    k->s1c2L = (k->s1 * k->c2) * k->L;
    k->c1c2L = (k->c1 * k->c2) * k->L;
    k->s2L = k->s2 * k->L;
    k->c2L = k->c2 * k->L;
}

/* the run across joint k of the cable at (ca, sa): its length, and its two partials into j */
static inline caic_real run_of(const joint_k *k, caic_real ca, caic_real sa, caic_real *j)
{
    const caic_real a = k->Rc * ca, b = k->Rc * sa;
    const caic_real x = k->c1 * a - k->s1s2 * b - k->s1c2L;
    const caic_real y = k->c2 * b - k->s2L;
    const caic_real zr = k->s1 * a + k->c1s2 * b + k->c1c2L;   /* d_z - L */
    const caic_real dx = x - k->Rp * ca, dy = y - k->Rp * sa, dz = zr + k->L;
    const caic_real run = CAIC_SQRT(dx * dx + dy * dy + dz * dz);
    j[0] = j[1] = CAIC_R(0.0);
    if (run > CAIC_R(0.0)) {   /* two holes at one point: no direction, no rate */
        j[0] = (dz * x - dx * zr) / run;
        j[1] = (y * (k->c1 * dz - k->s1 * dx) - dy * (k->s2 * b + k->c2L)) / run;
    }
    return run;
}

/* (sc: each joint's sines and cosines kept, (s1, c1, s2, c2) per joint, or NULL) */
static void local_pass(const caic_kin_chain *c, const caic_real *th, const caic_real *td,
                       caic_real *l, caic_real *ldot, caic_real *J, caic_real *sc)
{
    const size_t n = c->n_seg, nj = JPS * n, nc = CPS * n;
    size_t i, t;
    for (i = 0; i < nc; ++i) {
        if (l != NULL) l[i] = CAIC_R(0.0);
        if (ldot != NULL) ldot[i] = CAIC_R(0.0);
    }
    for (t = 0; t < n; ++t) {
        joint_k k;
        caic_real j[2];
        joint_of(c, th, t, &k);
        if (sc != NULL) {
            sc[4u * t] = k.s1;
            sc[4u * t + 1u] = k.c1;
            sc[4u * t + 2u] = k.s2;
            sc[4u * t + 3u] = k.c2;
        }
        if (J != NULL) {   /* the cables that end below joint t: zeros in its two columns */
            for (i = 0; i < CPS * t; ++i) J[i * nj + JPS * t] = J[i * nj + JPS * t + 1u] = CAIC_R(0.0);
        }
        /* one loop for each use the controller makes every cycle (the pose fit's lengths and
         * Jacobian, the desired lengths and rates), so that none tests what it is not given */
        if (l != NULL && J != NULL && ldot == NULL) {
            for (i = CPS * t; i < nc; ++i) {
                l[i] += run_of(&k, c->cs_cable[i][0], c->cs_cable[i][1], j);
                J[i * nj + JPS * t] = j[0];
                J[i * nj + JPS * t + 1u] = j[1];
            }
        } else if (l != NULL && ldot != NULL && J == NULL) {
            const caic_real td1 = td[JPS * t], td2 = td[JPS * t + 1u];
            for (i = CPS * t; i < nc; ++i) {
                l[i] += run_of(&k, c->cs_cable[i][0], c->cs_cable[i][1], j);
                ldot[i] += j[0] * td1 + j[1] * td2;
            }
        } else {
            for (i = CPS * t; i < nc; ++i) {
                const caic_real run = run_of(&k, c->cs_cable[i][0], c->cs_cable[i][1], j);
                if (l != NULL) l[i] += run;
                if (J != NULL) {
                    J[i * nj + JPS * t] = j[0];
                    J[i * nj + JPS * t + 1u] = j[1];
                }
                if (ldot != NULL) ldot[i] += j[0] * td[JPS * t] + j[1] * td[JPS * t + 1u];
            }
        }
    }
}

caic_status caic_kin_init(caic_kin_chain *c, const caic_kin_segment *segs, size_t n_seg)
{
    size_t j;
    if (c == NULL || segs == NULL) {
        return CAIC_ERR_NULL;
    }
    if (n_seg == 0u || n_seg > CAIC_KIN_MAX_SEG) {
        return CAIC_ERR_COUNT;
    }
    for (j = 0; j < n_seg; ++j) {
        if (!(CAIC_FINITE(segs[j].R_m) && segs[j].R_m > CAIC_R(0.0))) return CAIC_ERR_KIN_R;
        if (!(CAIC_FINITE(segs[j].L_m) && segs[j].L_m > CAIC_R(0.0))) return CAIC_ERR_KIN_L;
        if (!CAIC_FINITE(segs[j].phi_rad)) return CAIC_ERR_KIN_PHI;
    }
    c->n_seg = n_seg;
    for (j = 0; j < n_seg; ++j) {
        /* the three cables' directions from the first's: rotations by 2 pi/3 (no more trig) */
        const caic_real c0 = CAIC_COS(segs[j].phi_rad), s0 = CAIC_SIN(segs[j].phi_rad);
        caic_real *cs = c->cs_cable[CPS * j];
        c->seg[j] = segs[j];
        cs[0] = c0;
        cs[1] = s0;
        cs[2] = -HALF * c0 - SIN_2PI_3 * s0;
        cs[3] = SIN_2PI_3 * c0 - HALF * s0;
        cs[4] = -HALF * c0 + SIN_2PI_3 * s0;
        cs[5] = -SIN_2PI_3 * c0 - HALF * s0;
    }
    for (j = 0; j < CPS * n_seg; ++j) {   /* as caic_kin_hole_bends computed them each call */
        const caic_real phi = c->seg[j / CPS].phi_rad
                              + CAIC_R(6.283185307179586) * (caic_real)(j % CPS) / (caic_real)CPS;
        c->cs_hole[j][0] = CAIC_COS(phi);
        c->cs_hole[j][1] = CAIC_SIN(phi);
    }
    return CAIC_OK;
}

caic_status caic_kin_lengths(const caic_kin_chain *c, const caic_real *theta, caic_real *l)
{
    caic_status st = check_chain(c, theta, c != NULL ? JPS * c->n_seg : 0u);
    if (st != CAIC_OK) return st;
    if (l == NULL) return CAIC_ERR_NULL;
    local_pass(c, theta, NULL, l, NULL, NULL, NULL);
    return finite_out(l, CPS * c->n_seg);
}

caic_status caic_kin_rates(const caic_kin_chain *c, const caic_real *theta,
                           const caic_real *theta_dot, caic_real *l, caic_real *ldot)
{
    caic_status st = check_chain(c, theta, c != NULL ? JPS * c->n_seg : 0u);
    if (st != CAIC_OK) return st;
    st = check_chain(c, theta_dot, JPS * c->n_seg);
    if (st != CAIC_OK) return st;
    if (l == NULL || ldot == NULL) return CAIC_ERR_NULL;
    local_pass(c, theta, theta_dot, l, ldot, NULL, NULL);
    st = finite_out(l, CPS * c->n_seg);
    return st != CAIC_OK ? st : finite_out(ldot, CPS * c->n_seg);
}

caic_status caic_kin_jacobian(const caic_kin_chain *c, const caic_real *theta, caic_real *J)
{
    caic_status st = check_chain(c, theta, c != NULL ? JPS * c->n_seg : 0u);
    if (st != CAIC_OK) return st;
    if (J == NULL) return CAIC_ERR_NULL;
    local_pass(c, theta, NULL, NULL, NULL, J, NULL);
    return finite_jacobian(J, c->n_seg);
}

caic_status caic_kin_lengths_jacobian(const caic_kin_chain *c, const caic_real *theta, caic_real *l, caic_real *J,
                                      caic_real *sc)
{
    caic_status st = check_chain(c, theta, c != NULL ? JPS * c->n_seg : 0u);
    if (st != CAIC_OK) return st;
    if (l == NULL || J == NULL) return CAIC_ERR_NULL;
    local_pass(c, theta, NULL, l, NULL, J, sc);
    st = finite_out(l, CPS * c->n_seg);
    return st != CAIC_OK ? st : finite_jacobian(J, c->n_seg);
}

/* The Cholesky factor of symmetric positive definite N (n x n, row-major, its lower triangle
 * read) in place of that lower triangle; 0 when a pivot is not > 0. */
static int cholesky_factor(caic_real *N, size_t n)
{
    size_t i, j, k;
    for (j = 0; j < n; ++j) {
        caic_real d = N[j * n + j];
        for (k = 0; k < j; ++k) d -= N[j * n + k] * N[j * n + k];
        if (!(d > CAIC_R(0.0))) return 0;
        d = CAIC_SQRT(d);
        N[j * n + j] = d;
        for (i = j + 1; i + 1u < n; i += 2u) {   /* two rows a turn: row j's entries read once for both */
            const caic_real *a = N + i * n, *b = a + n, *r = N + j * n;
            caic_real v = a[j], w = b[j];
            for (k = 0; k < j; ++k) {
                v -= a[k] * r[k];
                w -= b[k] * r[k];
            }
            N[i * n + j] = v / d;
            N[(i + 1u) * n + j] = w / d;
        }
        if (i < n) {
            caic_real v = N[i * n + j];
            for (k = 0; k < j; ++k) v -= N[i * n + k] * N[j * n + k];
            N[i * n + j] = v / d;
        }
    }
    return 1;
}

/* Solve L L' x = g in place (x overwrites g), L from cholesky_factor. */
static void solve_factored(const caic_real *L, caic_real *g, size_t n)
{
    size_t i, k;
    for (i = 0; i < n; ++i) {          /* L y = g (each g[i] summed in a register, in order) */
        caic_real v = g[i];
        for (k = 0; k < i; ++k) v -= L[i * n + k] * g[k];
        g[i] = v / L[i * n + i];
    }
    for (i = n; i-- > 0;) {            /* L' x = y */
        caic_real v = g[i];
        for (k = i + 1; k < n; ++k) v -= L[k * n + i] * g[k];
        g[i] = v / L[i * n + i];
    }
}

/* J'J (lower triangle, the upper 0) into N, and J'e into g where e is not NULL, row by row: cable
 * i of segment i/3 has non-zero columns 0 .. 2(i/3 + 1) - 1 only. A segment's three rows share
 * those columns, so they are added together, each entry taking the three rows' products in row
 * order (the sums adding the rows one at a time would make, in the same order), N read and
 * written once per segment, not once per row. */
static void normal_equations(const caic_real *J, const caic_real *e, size_t nc, size_t nj,
                             caic_real *N, caic_real *g)
{
    size_t i, j, k;
    for (j = 0; j < nj * nj; ++j) N[j] = CAIC_R(0.0);
    if (e != NULL) {
        for (j = 0; j < nj; ++j) g[j] = CAIC_R(0.0);
    }
    for (i = 0; i < nc; i += CPS) {
        const caic_real *r0 = J + i * nj, *r1 = r0 + nj, *r2 = r1 + nj;
        const size_t nz = JPS * (i / CPS + 1u);
        for (j = 0; j < nz; ++j) {
            const caic_real a0 = r0[j], a1 = r1[j], a2 = r2[j];
            caic_real *Nj = N + j * nj;
            if (e != NULL) {
                caic_real v = g[j];
                v += a0 * e[i];
                v += a1 * e[i + 1u];
                v += a2 * e[i + 2u];
                g[j] = v;
            }
            for (k = 0; k <= j; ++k) {
                caic_real v = Nj[k];
                v += a0 * r0[k];
                v += a1 * r1[k];
                v += a2 * r2[k];
                Nj[k] = v;
            }
        }
    }
}

/* y[nc] = J x[nj] over each row's non-zero columns */
static void times_J(const caic_real *J, const caic_real *x, size_t nc, size_t nj, caic_real *y)
{
    size_t i, j;
    for (i = 0; i < nc; ++i) {
        caic_real v = CAIC_R(0.0);
        for (j = 0; j < JPS * (i / CPS + 1u); ++j) v += J[i * nj + j] * x[j];
        y[i] = v;
    }
}

/* the fits' arguments: the chain and its pose, the lengths (finite), the work, the count */
static caic_status fit_args(const caic_kin_chain *c, const caic_real *l_m, unsigned iterations,
                            const caic_real *theta, const caic_kin_fit_work *w)
{
    caic_status st = check_chain(c, theta, c != NULL ? JPS * c->n_seg : 0u);
    if (st != CAIC_OK) return st;
    if (l_m == NULL || w == NULL) return CAIC_ERR_NULL;
    if (!all_finite(l_m, CPS * c->n_seg)) return CAIC_ERR_NONFINITE;
    if (iterations == 0u || iterations > CAIC_KIN_FIT_MAX_ITER) return CAIC_ERR_COUNT;
    return CAIC_OK;
}

/* given: w->e and w->J hold the lengths and the Jacobian at theta (the first pass not made) */
static caic_status fit_full(const caic_kin_chain *c, const caic_real *l_m, unsigned iterations,
                            caic_real *theta, caic_real *residual_m, caic_kin_fit_work *w, int given)
{
    size_t nj, nc, i, j;
    unsigned it;
    caic_status st = fit_args(c, l_m, iterations, theta, w);
    if (st != CAIC_OK) return st;
    nj = JPS * c->n_seg;
    nc = CPS * c->n_seg;
    for (j = 0; j < nj; ++j) w->theta[j] = theta[j];
    for (it = 0; it < iterations; ++it) {
        if (it != 0u || !given) local_pass(c, w->theta, NULL, w->e, NULL, w->J, w->sc);
        for (i = 0; i < nc; ++i) w->e[i] = l_m[i] - w->e[i];
        normal_equations(w->J, w->e, nc, nj, w->N, w->step);
        if (!cholesky_factor(w->N, nj)) return CAIC_ERR_SINGULAR;
        solve_factored(w->N, w->step, nj);
        if (!all_finite(w->step, nj)) return CAIC_ERR_OVERFLOW;
        for (j = 0; j < nj; ++j) w->theta[j] += w->step[j];
    }
    if (!all_finite(w->theta, nj)) return CAIC_ERR_OVERFLOW;
    if (residual_m != NULL) {                    /* e - J step, of the last step */
        for (i = 0; i < nc; ++i) {
            caic_real r = w->e[i];
            for (j = 0; j < JPS * (i / CPS + 1u); ++j) r -= w->J[i * nj + j] * w->step[j];
            w->e[i] = r;
        }
        if (!all_finite(w->e, nc)) return CAIC_ERR_OVERFLOW;
        for (i = 0; i < nc; ++i) residual_m[i] = w->e[i];
    }
    for (j = 0; j < nj; ++j) theta[j] = w->theta[j];
    return CAIC_OK;
}

caic_status caic_kin_fit(const caic_kin_chain *c, const caic_real *l_m, unsigned iterations,
                         caic_real *theta, caic_real *residual_m, caic_kin_fit_work *w)
{
    return fit_full(c, l_m, iterations, theta, residual_m, w, 0);
}

caic_status caic_kin_fit_given(const caic_kin_chain *c, const caic_real *l_m, unsigned iterations,
                               caic_real *theta, caic_real *residual_m, caic_kin_fit_work *w)
{
    return fit_full(c, l_m, iterations, theta, residual_m, w, 1);
}

static caic_status static_torques(const caic_kin_chain *c, const caic_kin_statics *m, const caic_real *theta,
                                  const caic_real *sc, caic_real *tau)
{
    disc_frame f[CAIC_KIN_MAX_SEG + 1];
    caic_real S[2] = {CAIC_R(0.0), CAIC_R(0.0)}, M = CAIC_R(0.0);
    size_t s;
    int a, q;
    caic_status st = check_chain(c, theta, c != NULL ? JPS * c->n_seg : 0u);
    if (st != CAIC_OK) return st;
    if (m == NULL || tau == NULL) return CAIC_ERR_NULL;
    if (!(CAIC_FINITE(m->gravity_mps2) && m->gravity_mps2 >= CAIC_R(0.0))) return CAIC_ERR_COUNT;
    for (s = 0; s < c->n_seg; ++s) {
        if (!(CAIC_FINITE(m->support_Nm_per_rad[s]) && m->support_Nm_per_rad[s] >= CAIC_R(0.0))
            || !(CAIC_FINITE(m->disc_mass_kg[s]) && m->disc_mass_kg[s] >= CAIC_R(0.0))
            || !(CAIC_FINITE(m->cross_mass_kg[s]) && m->cross_mass_kg[s] >= CAIC_R(0.0))
            || !CAIC_FINITE(m->disc_com_m[s])) {
            return CAIC_ERR_COUNT;
        }
    }
    chain_frames(c, theta, sc, f);
    /* gravity (0, 0, -g m) . (w x arm) = -g m (w x arm)_z = -g m (w_x arm_y - w_y arm_x) is linear in
     * arm, so the sum over the bodies above joint s (discs s.., crosses s+1..) of m (body - P_s) is
     * S_s - M_s P_s with S_s and M_s those bodies' sums of m x and m: both from the tip down, one
     * pass (x and y only) */
    for (s = c->n_seg; s-- > 0;) {
        const disc_frame *d = &f[s + 1];
        caic_real P[2], w[2][2];
        for (a = 0; a < 2; ++a) {
            P[a] = f[s].o[a] + c->seg[s].L_m * f[s].r[a][2];
            S[a] += m->disc_mass_kg[s] * (d->o[a] + m->disc_com_m[s] * d->r[a][2]);
            w[0][a] = -f[s].r[a][1];
            w[1][a] = f[s].r[a][0] * d->c1 + f[s].r[a][2] * d->s1;
        }
        M += m->disc_mass_kg[s];
        for (q = 0; q < 2; ++q) {
            const caic_real arm0 = S[0] - M * P[0], arm1 = S[1] - M * P[1];
            const caic_real g = -(w[q][0] * arm1 - w[q][1] * arm0);
            tau[JPS * s + (size_t)q] = m->gravity_mps2 * g
                                       - m->support_Nm_per_rad[s] * theta[JPS * s + (size_t)q];
        }
        for (a = 0; a < 2; ++a) S[a] += m->cross_mass_kg[s] * P[a];   /* cross s: above joints 0..s-1 */
        M += m->cross_mass_kg[s];
    }
    return finite_out(tau, JPS * c->n_seg);
}

caic_status caic_kin_static_torques(const caic_kin_chain *c, const caic_kin_statics *m,
                                    const caic_real *theta, caic_real *tau)
{
    return static_torques(c, m, theta, NULL, tau);
}

caic_status caic_kin_static_torques_sc(const caic_kin_chain *c, const caic_kin_statics *m,
                                       const caic_real *theta, const caic_real *sc, caic_real *tau)
{
    return sc == NULL ? CAIC_ERR_NULL : static_torques(c, m, theta, sc, tau);
}

caic_status caic_kin_motion_space(const caic_kin_chain *c, const caic_real *theta,
                                  const caic_real *tau, const caic_real *T, caic_real *dT,
                                  caic_real *P, caic_kin_fit_work *w)
{
    size_t nj, nc, i, j, k;
    caic_status st = check_chain(c, theta, c != NULL ? JPS * c->n_seg : 0u);
    if (st != CAIC_OK) return st;
    if (w == NULL || (dT != NULL && (tau == NULL || T == NULL))) return CAIC_ERR_NULL;
    nj = JPS * c->n_seg;
    nc = CPS * c->n_seg;
    if (dT != NULL && !(all_finite(tau, nj) && all_finite(T, nc))) return CAIC_ERR_NONFINITE;
    local_pass(c, theta, NULL, NULL, NULL, w->J, NULL);
    normal_equations(w->J, NULL, nc, nj, w->N, NULL);
    if (!cholesky_factor(w->N, nj)) return CAIC_ERR_SINGULAR;
    if (P != NULL) {   /* P = J (J'J)^-1 J': column k is J (J'J)^-1 (row k of J)' */
        for (k = 0; k < nc; ++k) {
            for (j = 0; j < nj; ++j) w->theta[j] = w->J[k * nj + j];
            solve_factored(w->N, w->theta, nj);
            times_J(w->J, w->theta, nc, nj, w->e);
            for (i = 0; i < nc; ++i) P[i * nc + k] = w->e[i];
        }
        if (!all_finite(P, nc * nc)) return CAIC_ERR_OVERFLOW;
    }
    if (dT != NULL) {   /* x = (J'J)^-1 (tau - J'T), then dT = J x */
        for (j = 0; j < nj; ++j) {
            caic_real v = tau[j];
            for (i = CPS * (j / JPS); i < nc; ++i) v -= w->J[i * nj + j] * T[i];
            w->step[j] = v;
        }
        solve_factored(w->N, w->step, nj);
        times_J(w->J, w->step, nc, nj, w->e);
        if (!all_finite(w->e, nc)) return CAIC_ERR_OVERFLOW;
    }
    if (dT != NULL) {
        for (i = 0; i < nc; ++i) dT[i] = w->e[i];
    }
    return CAIC_OK;
}

static caic_status poses(const caic_kin_chain *c, const caic_real *theta, const caic_real *sc, caic_real *T)
{
    disc_frame f[CAIC_KIN_MAX_SEG + 1];
    size_t j;
    int a, b;
    caic_status st = check_chain(c, theta, c != NULL ? JPS * c->n_seg : 0u);
    if (st != CAIC_OK) return st;
    if (T == NULL) return CAIC_ERR_NULL;
    chain_frames(c, theta, sc, f);
    for (j = 0; j < c->n_seg; ++j) {
        caic_real *m = T + 16u * j;
        for (a = 0; a < 3; ++a) {
            for (b = 0; b < 3; ++b) m[4 * a + b] = f[j + 1].r[a][b];
            m[4 * a + 3] = f[j + 1].o[a];
        }
        m[12] = m[13] = m[14] = CAIC_R(0.0);
        m[15] = CAIC_R(1.0);
    }
    return finite_out(T, 16u * c->n_seg);
}

caic_status caic_kin_poses(const caic_kin_chain *c, const caic_real *theta, caic_real *T)
{
    return poses(c, theta, NULL, T);
}

static caic_status hole_bends(const caic_kin_chain *c, const caic_real *theta, const caic_real *sc, caic_real *T,
                              caic_real *bend)
{
    size_t cab, k, n, s;
    int a;
    caic_status st;
    if (bend == NULL) return CAIC_ERR_NULL;
    st = poses(c, theta, sc, T);
    if (st != CAIC_OK) return st;
    n = c->n_seg;
    for (cab = 0; cab < CPS * n; ++cab) {
        const caic_real hole[3] = {c->cs_hole[cab][0], c->cs_hole[cab][1], CAIC_R(0.0)};
        caic_real p[3], u[3] = {CAIC_R(0.0), CAIC_R(0.0), CAIC_R(1.0)}, sum = CAIC_R(0.0);
        caic_real nu = CAIC_R(1.0);   /* |u|: the axis', then the last run's (its nv) */
        s = cab / CPS;
        for (a = 0; a < 3; ++a) p[a] = c->seg[0].R_m * hole[a];
        for (k = 0; k <= s; ++k) {   /* the run from the last hole to disc k's */
            const caic_real *m = T + 16u * k, R = c->seg[k + 1u < n ? k + 1u : n - 1u].R_m;
            caic_real q[3], v[3], dot, nv, cs;
            for (a = 0; a < 3; ++a) {
                q[a] = m[4 * a] * (R * hole[0]) + m[4 * a + 1] * (R * hole[1]) + m[4 * a + 2] * (R * hole[2]) + m[4 * a + 3];
                v[a] = q[a] - p[a];
            }
            dot = u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
            nv = CAIC_SQRT(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
            cs = dot / (nu * nv);
            cs = cs < CAIC_R(-1.0) ? CAIC_R(-1.0) : (cs > CAIC_R(1.0) ? CAIC_R(1.0) : cs);
            sum += CAIC_ACOS(cs);
            for (a = 0; a < 3; ++a) {
                p[a] = q[a];
                u[a] = v[a];
            }
            nu = nv;
        }
        bend[cab] = sum;
    }
    return finite_out(bend, CPS * n);
}

caic_status caic_kin_hole_bends(const caic_kin_chain *c, const caic_real *theta, caic_real *T, caic_real *bend)
{
    return hole_bends(c, theta, NULL, T, bend);
}

caic_status caic_kin_hole_bends_sc(const caic_kin_chain *c, const caic_real *theta, const caic_real *sc, caic_real *T,
                                   caic_real *bend)
{
    return sc == NULL ? CAIC_ERR_NULL : hole_bends(c, theta, sc, T, bend);
}

/* The per-segment pose fit: J is block lower triangular (segment s's cables run only through
 * joints 0..s), so one Gauss-Newton step solves it block by block from the base: segment s's
 * joint step is the least-squares solution of its own 3 x 2 block, J_ss step_s = e_s - sum over
 * t < s of J_st step_t, through its 2 x 2 normal equations. Each segment's redundant direction
 * stays in its own residual. O(Jacobian entries) a step, where the whole normal equations are
 * O(joints^3). */
static caic_status fit_seg(const caic_kin_chain *c, const caic_real *l_m, unsigned iterations,
                           caic_real *theta, caic_real *residual_m, caic_kin_fit_work *w, int given)
{
    size_t nj, nc, i, j, s;
    unsigned it;
    int cab;
    caic_status st = fit_args(c, l_m, iterations, theta, w);
    if (st != CAIC_OK) return st;
    nj = JPS * c->n_seg;
    nc = CPS * c->n_seg;
    for (j = 0; j < nj; ++j) w->theta[j] = theta[j];
    for (it = 0; it < iterations; ++it) {
        if (it != 0u || !given) local_pass(c, w->theta, NULL, w->e, NULL, w->J, w->sc);
        for (i = 0; i < nc; ++i) w->e[i] = l_m[i] - w->e[i];
        for (s = 0; s < c->n_seg; ++s) {
            caic_real a = CAIC_R(0.0), b = CAIC_R(0.0), d = CAIC_R(0.0), g0 = CAIC_R(0.0), g1 = CAIC_R(0.0), det;
            for (cab = 0; cab < 3; ++cab) {   /* e_s less the earlier joints' steps, then J_ss' J_ss */
                const size_t r = CPS * s + (size_t)cab;
                const caic_real *row = w->J + r * nj;
                caic_real v = w->e[r];
                for (j = 0; j < JPS * s; ++j) v -= row[j] * w->step[j];
                w->e[r] = v;   /* now the right-hand side of segment s's block */
                a += row[JPS * s] * row[JPS * s];
                b += row[JPS * s] * row[JPS * s + 1u];
                d += row[JPS * s + 1u] * row[JPS * s + 1u];
                g0 += row[JPS * s] * v;
                g1 += row[JPS * s + 1u] * v;
            }
            det = a * d - b * b;
            if (!(a > CAIC_R(0.0)) || !(det > CAIC_R(0.0))) return CAIC_ERR_SINGULAR;
            w->step[JPS * s] = (d * g0 - b * g1) / det;
            w->step[JPS * s + 1u] = (a * g1 - b * g0) / det;
        }
        if (!all_finite(w->step, nj)) return CAIC_ERR_OVERFLOW;
        for (j = 0; j < nj; ++j) w->theta[j] += w->step[j];
    }
    if (!all_finite(w->theta, nj)) return CAIC_ERR_OVERFLOW;
    if (residual_m != NULL) {   /* each block's right-hand side less its own step's image */
        for (s = 0; s < c->n_seg; ++s) {
            for (cab = 0; cab < 3; ++cab) {
                const size_t r = CPS * s + (size_t)cab;
                const caic_real *row = w->J + r * nj;
                w->e[r] -= row[JPS * s] * w->step[JPS * s] + row[JPS * s + 1u] * w->step[JPS * s + 1u];
            }
        }
        if (!all_finite(w->e, nc)) return CAIC_ERR_OVERFLOW;
        for (i = 0; i < nc; ++i) residual_m[i] = w->e[i];
    }
    for (j = 0; j < nj; ++j) theta[j] = w->theta[j];
    return CAIC_OK;
}

caic_status caic_kin_fit_seg(const caic_kin_chain *c, const caic_real *l_m, unsigned iterations,
                             caic_real *theta, caic_real *residual_m, caic_kin_fit_work *w)
{
    return fit_seg(c, l_m, iterations, theta, residual_m, w, 0);
}

caic_status caic_kin_fit_seg_given(const caic_kin_chain *c, const caic_real *l_m, unsigned iterations,
                                   caic_real *theta, caic_real *residual_m, caic_kin_fit_work *w)
{
    return fit_seg(c, l_m, iterations, theta, residual_m, w, 1);
}
