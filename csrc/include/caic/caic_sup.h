/**
 * @file caic_sup.h
 * @brief The supervisor: one call per cycle after the coordinator, for m actuators (three per
 * segment), that checks the sensors, the mechanism and the controller against configured bounds
 * and reacts: it would run on the RT target, beside the law.
 *
 * Checks (caic_sup_check_id), each with a bound in the config, a debounce in cycles (it fires
 * when its condition has held that many cycles in a row; 0 and 1: at once) and a reaction:
 *   sensors     SENSOR_NONFINITE  a tension or length is NaN or infinite
 *               TENSION_RANGE     T < -tension_noise_N or T > tension_range_N (the ADC at a rail)
 *               TENSION_STEP      |T - T_prev| > tension_step_N (faster than the cable can do)
 *               LENGTH_STEP       |l - l_prev| > length_step_m (faster than the nut can travel)
 *               STUCK             T within stuck_band_N of where it was when the command started
 *                                 moving, while the command moved by more than stuck_cmd, or (if
 *                                 stuck_length_m > 0) while the length moved by more than
 *                                 stuck_length_m since then: a live reading leaves its code within a
 *                                 few cycles (the amplifier's noise), so one that holds it while the
 *                                 nut travels is frozen, even where the command barely moves
 *               STALE             the feedback's sequence number is the last cycle's again
 *   mechanism   SLACK             T < slack_N
 *               OVER_TENSION      T > T_max_N[i] (the wire's breaking load over a safety factor)
 *               JOINT_RANGE       |theta_j| > joint_max_rad (the pose estimated from the lengths)
 *               LOAD_SUM          the coordinator's eq. (36) flags (CAIC_COORD_LOAD_SUM, TORQUE)
 *   controller  ESTIMATES         |w| > w_max (divergent adaptation)
 *               CMD_SAT           the command at its limit (CAIC_COORD_CMD_SAT)
 *               CTRL_NONFINITE    a command or estimate is NaN or infinite
 *               LENGTH_FIT        |r| > length_fit_m: the measured lengths fit no pose of the model
 *                                 (in->fit_r, each cable's residual after the pose estimate: a cable
 *                                 that creeps or slips, an encoder that miscounts; a segment of
 *                                 three cables has one redundant direction, so its residual names
 *                                 the segment, any of its cables first)
 *               FOLLOWING         |e| > following_max: the drive does not follow what it is asked
 *                                 (in->following_e, the inner loop's error in its own unit: the
 *                                 tension set-point less the tension, or the desired length less
 *                                 the length; a motor that is dead or runs away), or (if stall_cmd
 *                                 > 0) the command the drive's motion does not explain is at least
 *                                 stall_cmd: |cmd| - s / (stall_speed_m_s dt_s), s the length's step
 *                                 this cycle the way the command drives it (a positive command winds
 *                                 in: l falls; a step within stall_length_m, half a count, is none;
 *                                 against the command or with none, s < 0), stall_speed_m_s the
 *                                 nut's unloaded speed at a command of 1. A healthy drive's is the share of its
 *                                 command its load takes; a dead winding's or a jammed nut's is its
 *                                 whole command, whether its encoder stands or creeps the way the
 *                                 cable pulls it; a nut driven against its command adds its speed.
 *                                 An integral that keeps the live cables on their set-points hides
 *                                 none of it
 *   sensors     STATICS           |r_j| > statics_max_Nm on a joint: the measured tensions do not
 *               (in statics)      carry the joint torques the mechanism needs at the estimated pose
 *                                 (in->statics_r, per joint: J(theta)' T less the support, gravity
 *                                 and preload torques of the controller's statics model at theta,
 *                                 caic_kin_static_torques), low-passed over statics_filter_s (the
 *                                 load cells' quantisation and noise average out; a bias does not;
 *                                 a cycle without a residual keeps the filter). A tension reading that is stuck, offset
 *                                 or drifting shows here whether or not anything moves (a load cell
 *                                 that lies in the motion space; an error along the preloads' null
 *                                 space is no torque and shows only through SLACK or OVER_TENSION)
 *
 * Reactions and the state machine (caic_sup_state):
 *   RUN --HOLD reaction--> HOLD --STOP reaction--> STOP; RUN --STOP reaction--> STOP.
 *   WARN records the fault and leaves the state. HOLD: the caller freezes the adaptive estimates
 *   and drives every cable to out->hold_T_N, which ramps from the tensions at entry to the
 *   preloads over hold_ramp_s (through the force loop). STOP: the caller commands zero and, on
 *   CAN, quick-stops every drive. The state never goes back and fault bits stay latched (with the
 *   first fault's check, actuator or joint, and cycle, and those of the first that moved the
 *   state, which may be a later one: a WARN can come first) until caic_sup_reset, which succeeds only
 *   once no check's condition holds on the inputs it is given.
 * Online reconfiguration: caic_sup_configure validates a whole new config and swaps it in at the
 * start of the next step, or rejects it whole (the field named) and keeps the old one.
 * Black box: a ring buffer in caller memory of the last rows cycles, each row (caic_sup_row_len):
 *   cycle, state, active checks (as a number), then T[m], l[m], cmd[m], w[4m], coordinator flags[m].
 * No malloc, no globals; the per-actuator state is double-buffered like the rest of the core: a
 * step that fails (a NULL pointer) leaves everything as it was.
 */
#ifndef CAIC_SUP_H
#define CAIC_SUP_H

#include <stdint.h>

#include "caic/caic_coord.h"
#include "caic/caic_kin.h"
#include "caic/caic_types.h"

#ifdef __cplusplus
extern "C" {
#endif

#define CAIC_SUP_MAX CAIC_COORD_MAX                  /**< actuators */
#define CAIC_SUP_MAX_JOINTS CAIC_KIN_MAX_JOINTS   /**< joints of the pose estimate */

typedef enum {
    CAIC_SUP_SENSOR_NONFINITE = 0,
    CAIC_SUP_TENSION_RANGE = 1,
    CAIC_SUP_TENSION_STEP = 2,
    CAIC_SUP_LENGTH_STEP = 3,
    CAIC_SUP_STUCK = 4,
    CAIC_SUP_STALE = 5,
    CAIC_SUP_SLACK = 6,
    CAIC_SUP_OVER_TENSION = 7,
    CAIC_SUP_JOINT_RANGE = 8,
    CAIC_SUP_LOAD_SUM = 9,
    CAIC_SUP_ESTIMATES = 10,
    CAIC_SUP_CMD_SAT = 11,
    CAIC_SUP_CTRL_NONFINITE = 12,
    CAIC_SUP_FOLLOWING = 13,
    CAIC_SUP_LENGTH_FIT = 14,
    CAIC_SUP_STATICS = 15,
    CAIC_SUP_N_CHECKS = 16
} caic_sup_check_id;

typedef enum { CAIC_SUP_RUN = 0, CAIC_SUP_HOLD = 1, CAIC_SUP_STOP = 2 } caic_sup_state;

/** A check's reaction: WARN (recorded), HOLD, STOP (the states they lead to). */
typedef enum { CAIC_SUP_WARN = 0, CAIC_SUP_REACT_HOLD = 1, CAIC_SUP_REACT_STOP = 2, CAIC_SUP_OFF = 3 } caic_sup_reaction;

typedef struct {
    uint16_t debounce;   /**< cycles the condition must hold in a row (0, 1: at once) */
    uint8_t reaction;    /**< caic_sup_reaction; CAIC_SUP_OFF: the check is not made */
} caic_sup_rule;

typedef struct {
    caic_sup_rule rule[CAIC_SUP_N_CHECKS];
    caic_real tension_noise_N;  /**< [N] below -this a tension is out of range, >= 0 */
    caic_real tension_range_N;  /**< [N] the sensor's range (its upper rail), > 0 */
    caic_real tension_step_N;   /**< [N] the largest tension step a cycle can make, > 0 */
    caic_real length_step_m;    /**< [m] the largest length step a cycle can make, > 0 */
    caic_real stuck_band_N;     /**< [N] a tension within this of its reference is "not moving", >= 0 */
    caic_real stuck_cmd;        /**< [command] a command that moved more than this should move it, > 0 */
    caic_real slack_N;          /**< [N] below this a cable is slack */
    caic_real joint_max_rad;    /**< [rad] the joints' range, > 0 */
    caic_real w_max;            /**< bound on every adaptive estimate, > 0 */
    caic_real hold_ramp_s;      /**< [s] HOLD's ramp to the preloads, >= 0 */
    caic_real following_max;    /**< the largest following error, in its unit (N or m), > 0 */
    caic_real length_fit_m;     /**< [m] the largest residual of the lengths' pose fit, > 0 */
    caic_real statics_max_Nm;   /**< [N m] the largest statics residual on a joint (filtered), > 0 */
    caic_real statics_filter_s; /**< [s] the residual's first-order low-pass before the bound, >= 0 (0: none) */
    caic_real stuck_length_m;   /**< [m] STUCK: a length that moved more than this should move T, >= 0 (0: off) */
    caic_real stall_cmd;        /**< [command] FOLLOWING: this much command that the motion does not explain is a stall, >= 0 (0: off) */
    caic_real stall_length_m;   /**< [m] FOLLOWING: a length step a cycle no larger than this is a still nut, >= 0 */
    caic_real stall_speed_m_s;  /**< [m/s] FOLLOWING: the nut's unloaded speed at a command of 1, >= 0 (> 0 if stall_cmd > 0) */
    caic_real dt_s;             /**< [s] the cycle, > 0 */
    caic_real T_max_N[CAIC_SUP_MAX];  /**< [N] per actuator, each > slack_N */
} caic_sup_cfg;

typedef struct {
    const caic_real *T_N;       /**< measured tensions [m] values, required */
    const caic_real *l_m;       /**< measured lengths [m], required */
    const caic_real *cmd;       /**< this cycle's commands [m], or NULL */
    const caic_real *w;         /**< the adaptive estimates [4m], or NULL */
    const caic_real *theta_rad; /**< the pose estimated from the lengths [n_joints], or NULL */
    const uint16_t *flags;      /**< the coordinator's flags [m], or NULL */
    const caic_real *following_e; /**< the inner loop's following errors [m], or NULL: not checked */
    const caic_real *fit_r;     /**< the lengths' residuals after the pose fit [m] (m), or NULL: not checked */
    const caic_real *statics_r; /**< the statics residuals [N m] (n_joints), or NULL: not checked */
    uint32_t seq;               /**< the feedback's sequence number or time stamp, if has_seq */
    uint8_t has_seq;
} caic_sup_in;

typedef struct {
    caic_sup_state state;
    uint32_t active;       /**< bit per check: fired (debounced) this cycle */
    uint32_t latched;      /**< bit per check: fired since the last reset (sticky) */
    int first_check;       /**< the first fault since the last reset: its check, or -1 */
    int first_index;       /**< its actuator (or joint, for JOINT_RANGE and STATICS; 0 for STALE) */
    uint32_t first_cycle;  /**< its cycle (cycles count from init) */
    int cause_check;       /**< the first fault that moved the state (to HOLD or STOP): its check, or -1 */
    int cause_index;       /**< its actuator (or joint) */
    uint32_t cause_cycle;  /**< its cycle */
    caic_real *hold_T_N;   /**< [m] HOLD's set-points, written while in HOLD; may be NULL */
} caic_sup_out;

typedef struct {
    uint16_t count[CAIC_SUP_N_CHECKS][CAIC_SUP_MAX];
    caic_real T_prev[CAIC_SUP_MAX];
    caic_real l_prev[CAIC_SUP_MAX];
    caic_real T_ref[CAIC_SUP_MAX];     /**< STUCK: the tension when the command's move began */
    caic_real cmd_ref[CAIC_SUP_MAX];   /**< STUCK: the command then */
    caic_real l_ref[CAIC_SUP_MAX];     /**< STUCK: the length then */
    caic_real statics_f[CAIC_SUP_MAX_JOINTS];  /**< STATICS: the filtered residuals (0 at init) */
    uint32_t seq_prev;
    uint32_t counting;     /**< bit per check: some count[check][i] of this slot is not 0 */
    uint8_t primed;
} caic_sup_slot;

typedef struct {
    caic_sup_cfg cfg;
    caic_sup_cfg pending;     /**< a validated config waiting for the next step */
    unsigned has_pending;
    size_t m, n_joints;
    caic_real preload_N[CAIC_SUP_MAX];
    caic_sup_slot slot[2];
    unsigned cur;
    caic_sup_state state;
    uint32_t latched;
    int first_check, first_index;
    uint32_t first_cycle, cycle;
    int cause_check, cause_index;
    uint32_t cause_cycle;
    caic_real hold_from_N[CAIC_SUP_MAX];
    uint32_t hold_start;
    caic_real *bb;            /**< the black box: bb_rows rows of caic_sup_row_len(m), caller-owned */
    size_t bb_rows, bb_head, bb_count;
} caic_sup;

/** Reals per black-box row for m actuators: 3 + 8m. */
size_t caic_sup_row_len(size_t m);

/** Check a config for m actuators; CAIC_ERR_SUP_* names the bad field. */
caic_status caic_sup_check(const caic_sup_cfg *cfg, size_t m);

/** Set up m actuators (1..CAIC_SUP_MAX) with n_joints joints (0..CAIC_SUP_MAX_JOINTS), preloads
 * [N] and a black box of bb_rows rows on bb (NULL, 0: none). On error *s is unchanged. */
caic_status caic_sup_init(caic_sup *s, const caic_sup_cfg *cfg, size_t m, size_t n_joints,
                          const caic_real *preload_N, caic_real *bb, size_t bb_rows);

/** A new config, validated whole: taken at the start of the next step, or refused with the
 * field named (the running config unchanged). */
caic_status caic_sup_configure(caic_sup *s, const caic_sup_cfg *cfg);

/** One cycle: the checks on in, the state machine, HOLD's set-points, a black-box row. */
caic_status caic_sup_step(caic_sup *s, const caic_sup_in *in, caic_sup_out *out);

/** Back to RUN with no fault latched, if no check's condition holds on in (the cause gone);
 * CAIC_ERR_SUP_CAUSE (nothing changed) otherwise. */
caic_status caic_sup_reset(caic_sup *s, const caic_sup_in *in);

/** The black box in time order: *first is the oldest row's index, *count the rows held. */
caic_status caic_sup_blackbox(const caic_sup *s, size_t *first, size_t *count);

#ifdef __cplusplus
}
#endif

#endif /* CAIC_SUP_H */
