/**
 * @file caic_kin.h
 * @brief Cable kinematics of a chain of 2-DOF cable-driven segments (eqs. 1, 33-35).
 *
 * Segment j (1-based) is a universal joint at half-length L_j: disc j sits L_j beyond the joint,
 * the joint L_j above disc j-1, and T_j(theta1, theta2) of eq. (1) takes disc j's frame to disc
 * j-1's (a rotation -theta1 about y, then theta2 about x). Segment j has three cables at angles
 * phi_j + 2*pi*c/3 (c = 0, 1, 2): each ends on disc j at radius R_j and passes through a guide hole
 * at the same angle in every disc below it (radius R_1 in the base disc 0, R_k in disc k), so its
 * length is the sum of the straight runs between consecutive discs (eq. 33 for one segment).
 * Joint angles are ordered (theta1, theta2) per segment; cables by segment, then c.
 * Rates are the Jacobian's closed form times theta_dot (no differences); the Jacobian is d l/d theta.
 */
#ifndef CAIC_KIN_H
#define CAIC_KIN_H

#include "caic/caic_types.h"

#ifdef __cplusplus
extern "C" {
#endif

/** The most segments a chain may have (stack use grows with it). */
#define CAIC_KIN_MAX_SEG 12
/** The topology, named once: each segment's cables (120 degrees apart) and joints (theta1, theta2). */
#define CAIC_KIN_CABLES_PER_SEG 3
#define CAIC_KIN_JOINTS_PER_SEG 2
#define CAIC_KIN_MAX_CABLES (CAIC_KIN_CABLES_PER_SEG * CAIC_KIN_MAX_SEG)
#define CAIC_KIN_MAX_JOINTS (CAIC_KIN_JOINTS_PER_SEG * CAIC_KIN_MAX_SEG)

typedef struct {
    caic_real R_m;     /**< [m] radius of the segment's moving disc (cable circle), > 0 */
    caic_real L_m;     /**< [m] half-length of the universal joint, > 0 */
    caic_real phi_rad; /**< [rad] angle of the segment's first cable from x, finite */
} caic_kin_segment;

typedef struct {
    size_t n_seg;
    caic_kin_segment seg[CAIC_KIN_MAX_SEG];
    caic_real cs_cable[CAIC_KIN_MAX_CABLES][2];   /**< derived at init: cos and sin of each cable's angle */
    caic_real cs_hole[CAIC_KIN_MAX_CABLES][2];    /**< derived at init: caic_kin_hole_bends' hole directions */
} caic_kin_chain;

/* Every function below returns CAIC_ERR_NONFINITE for a NaN or infinite input (nothing written)
 * and CAIC_ERR_OVERFLOW when finite inputs gave a non-finite output (a chain of absurd size:
 * the outputs are then not to be used). */

/** Validate and copy n_seg segments (1..CAIC_KIN_MAX_SEG); on error *c is unchanged. */
caic_status caic_kin_init(caic_kin_chain *c, const caic_kin_segment *segs, size_t n_seg);

/** Cable lengths l[3*n_seg] [m] at joint angles theta[2*n_seg] [rad]. */
caic_status caic_kin_lengths(const caic_kin_chain *c, const caic_real *theta, caic_real *l);

/** Lengths l[3*n_seg] and rates ldot[3*n_seg] [m/s] at theta and theta_dot[2*n_seg] [rad/s]. */
caic_status caic_kin_rates(const caic_kin_chain *c, const caic_real *theta,
                           const caic_real *theta_dot, caic_real *l, caic_real *ldot);

/** The Jacobian J = dl/dtheta, row-major (3*n_seg) x (2*n_seg) [m/rad]. */
caic_status caic_kin_jacobian(const caic_kin_chain *c, const caic_real *theta, caic_real *J);

/** Lengths l[3*n_seg] and the Jacobian J at theta from one pass over the chain: the values
 * caic_kin_lengths and caic_kin_jacobian give, and those the pose fits compute at their start;
 * sc[4*n_seg] (NULL: not wanted) the joints' sines and cosines the pass formed, as
 * caic_kin_fit_work's sc. */
caic_status caic_kin_lengths_jacobian(const caic_kin_chain *c, const caic_real *theta, caic_real *l, caic_real *J,
                                      caic_real *sc);

/** Work memory of caic_kin_fit for the largest chain (caller-owned: a static on a target). */
typedef struct {
    caic_real J[CAIC_KIN_MAX_CABLES * CAIC_KIN_MAX_JOINTS]; /**< [m/rad] the Jacobian, row-major */
    caic_real N[CAIC_KIN_MAX_JOINTS * CAIC_KIN_MAX_JOINTS]; /**< J'J, then its Cholesky factor */
    caic_real e[CAIC_KIN_MAX_CABLES];                        /**< [m] length error at the estimate */
    caic_real step[CAIC_KIN_MAX_JOINTS];                     /**< [rad] the Gauss-Newton step */
    caic_real theta[CAIC_KIN_MAX_JOINTS];                    /**< [rad] the estimate being refined */
    caic_real sc[2 * CAIC_KIN_MAX_JOINTS];  /**< each joint's sin theta1, cos theta1, sin theta2, cos theta2 at
                                              the fit's last pass over the chain (with one step: at the
                                              pose it started from) */
} caic_kin_fit_work;

/**
 * The pose fit: `iterations` (1..CAIC_KIN_FIT_MAX_ITER) Gauss-Newton steps from the estimate
 * theta[2*n_seg] [rad] toward the pose whose cable lengths are l_m[3*n_seg] [m], each the solution
 * of the normal equations J'J step = J'e (Cholesky, no pivoting: J'J is symmetric positive
 * definite wherever the chain's Jacobian has full column rank), e = l_m - lengths(theta). A fixed
 * count, so the cost of a cycle is known; one step a cycle from the last cycle's estimate tracks a
 * moving pose. On success theta is the new estimate and residual_m[3*n_seg] (NULL: not wanted) the
 * lengths' residual after the last step to first order, e - J step: the part of the length error
 * that no pose explains. CAIC_ERR_SINGULAR when J'J has a pivot <= 0 (a singular pose),
 * CAIC_ERR_COUNT for an iteration count out of range; on any error theta and residual_m are
 * unchanged.
 */
#define CAIC_KIN_FIT_MAX_ITER 8u
caic_status caic_kin_fit(const caic_kin_chain *c, const caic_real *l_m, unsigned iterations,
                         caic_real *theta, caic_real *residual_m, caic_kin_fit_work *w);

/**
 * The pose fit by segments: as caic_kin_fit, but each Gauss-Newton step solves the block lower
 * triangular J step = e segment by segment from the base (segment s's cables run through joints
 * 0..s only): segment s's two joint steps are the least-squares solution of its own three cables'
 * equations after the steps of the joints below, through a 2 x 2 normal equation. The same pose
 * where the lengths fit one exactly; with a length error, each segment's redundant direction is
 * left in that segment's residual (the earlier joints are not moved to share it). Its cost is
 * that of the Jacobian (O(cables x segments)), where caic_kin_fit's normal equations are
 * O(joints^3). CAIC_ERR_SINGULAR when a segment's block is not of full column rank.
 */
caic_status caic_kin_fit_seg(const caic_kin_chain *c, const caic_real *l_m, unsigned iterations,
                             caic_real *theta, caic_real *residual_m, caic_kin_fit_work *w);

/**
 * caic_kin_fit and caic_kin_fit_seg where w->e, w->J and w->sc already hold the lengths, the
 * Jacobian and the joints' sines and cosines at theta (caic_kin_lengths_jacobian(c, theta, w->e,
 * w->J, w->sc), theta as passed here): the first
 * step's pass over the chain is not made again, and the result is the same, bit for bit. A
 * controller that evaluated this pose after the last cycle's fit (its statics check) saves a pass.
 */
caic_status caic_kin_fit_given(const caic_kin_chain *c, const caic_real *l_m, unsigned iterations,
                               caic_real *theta, caic_real *residual_m, caic_kin_fit_work *w);
caic_status caic_kin_fit_seg_given(const caic_kin_chain *c, const caic_real *l_m, unsigned iterations,
                                   caic_real *theta, caic_real *residual_m, caic_kin_fit_work *w);

/** The controller's statics model of a chain: what the cables must carry to hold a pose. */
typedef struct {
    caic_real support_Nm_per_rad[CAIC_KIN_MAX_SEG]; /**< [N m/rad] each joint's support, both axes, >= 0 */
    caic_real disc_mass_kg[CAIC_KIN_MAX_SEG];       /**< [kg] each moving disc with its fittings, >= 0 */
    caic_real disc_com_m[CAIC_KIN_MAX_SEG];         /**< [m] its centre of mass above its cable plane */
    caic_real cross_mass_kg[CAIC_KIN_MAX_SEG];      /**< [kg] each joint's cross, at the joint centre, >= 0 */
    caic_real gravity_mps2;                         /**< [m/s^2] along -z of the base, >= 0 */
} caic_kin_statics;

/**
 * The joint torques tau[2*n_seg] [N m] the cables must give to hold the chain still at theta:
 * the cables' generalised force is -J'T (a tension shortens its cable), the supports' -K theta,
 * gravity's the sum over the bodies above each joint of m g . (w x (p - P)) (w the joint's axis
 * through its centre P), so at rest J'T = tau = gravity's - K theta. CAIC_ERR_COUNT for a
 * negative mass, support or gravity (nothing written).
 */
caic_status caic_kin_static_torques(const caic_kin_chain *c, const caic_kin_statics *m,
                                    const caic_real *theta, caic_real *tau);
/** The same, with the joints' sines and cosines at theta given (sc[4*n_seg], as a pass over the
 * chain formed them: caic_kin_fit_work's sc), not formed again: the same torques, bit for bit. */
caic_status caic_kin_static_torques_sc(const caic_kin_chain *c, const caic_kin_statics *m,
                                       const caic_real *theta, const caic_real *sc, caic_real *tau);

/**
 * The motion space of the cables at theta (the range of J, whose orthogonal complement holds the
 * preloads: no joint torque, no motion). dT[3*n_seg] (NULL: not wanted) is the smallest tension
 * change [N] in it that makes the cables' joint torques J'(T + dT) equal tau[2*n_seg] [N m]:
 * dT = J (J'J)^-1 (tau - J'T); P[(3*n_seg)^2] (NULL: not wanted) is the projector onto it,
 * J (J'J)^-1 J', row-major, symmetric. CAIC_ERR_SINGULAR where J'J is not positive definite.
 * w: work memory (as caic_kin_fit's). tau and T are needed only for dT (NULL otherwise).
 */
caic_status caic_kin_motion_space(const caic_kin_chain *c, const caic_real *theta,
                                  const caic_real *tau, const caic_real *T, caic_real *dT,
                                  caic_real *P, caic_kin_fit_work *w);

/**
 * Every moving disc's frame in the base frame: T[16*n_seg], for disc j (1-based) the row-major
 * homogeneous transform T_1 T_2 ... T_j of eq. (1), its origin at the disc's centre in its cable
 * plane [m]. The last one's origin is the tip.
 */
caic_status caic_kin_poses(const caic_kin_chain *c, const caic_real *theta, caic_real *T);

/**
 * Each cable's bend over its guide holes [rad], bend[3*n_seg]: at the base's hole from the axis
 * (the wire comes up from its nut along it) to the run to the next disc, and at every disc it
 * passes the angle between the run into and the run out of its hole, summed: what the capstan
 * e^(mu bend) of the holes' friction acts over. Cable c of segment s has its holes at phi_s +
 * 2 pi (c mod 3) / 3 on every disc it passes, at disc k's radius R_(k+1) (the last disc's own
 * R). T: work memory, 16*n_seg values (caic_kin_poses' frames on return).
 */
caic_status caic_kin_hole_bends(const caic_kin_chain *c, const caic_real *theta, caic_real *T, caic_real *bend);
/** The same, with the joints' sines and cosines at theta given (as caic_kin_static_torques_sc). */
caic_status caic_kin_hole_bends_sc(const caic_kin_chain *c, const caic_real *theta, const caic_real *sc, caic_real *T,
                                   caic_real *bend);

#ifdef __cplusplus
}
#endif

#endif /* CAIC_KIN_H */
