/**
 * @file caic_pid.h
 * @brief The inner force loop: a PID on tension error, for a bank of n actuators.
 *
 * Per actuator, with e = setpoint - measured at each sample:
 *   P = kp * e
 *   I += ki * dt_s * e           (held while it would push further into saturation, see below)
 *   D = kd * filtered -d(measured)/dt, derivative on the measurement through a first-order low
 *       pass of time constant tau_d_s (backward Euler: D = a*D - kd*(1-a)*(y - y_prev)/dt with
 *       a = tau_d_s/(tau_d_s + dt_s)); zero on the first sample, so neither a setpoint step nor the
 *       first measurement kicks.
 *   out = clamp(P + I + D, out_min, out_max)
 * Anti-windup by clamping the integrator: while the unclamped output is beyond a limit, an
 * increment towards that limit may only bring the output up to the limit (never move the
 * integrator further out than it was); while the caller flags the actuator as saturated downstream,
 * an increment in the direction of the output's sign is dropped. Increments that shrink the output
 * are always kept, so the loop leaves saturation as soon as the error reverses.
 *
 * State is double-buffered like the AIC bank: an error leaves it as it was, and the outputs then
 * hold their last values.
 */
#ifndef CAIC_PID_H
#define CAIC_PID_H

#include <stdint.h>

#include "caic/caic_types.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    caic_real kp;       /**< [out/N] proportional gain, >= 0 */
    caic_real ki;       /**< [out/(N s)] integral gain, >= 0 */
    caic_real kd;       /**< [out s/N] derivative gain, >= 0 */
    caic_real tau_d_s;  /**< [s] derivative filter time constant, >= 0 (0: unfiltered) */
    caic_real out_min;  /**< [out] lower output limit */
    caic_real out_max;  /**< [out] upper output limit, > out_min */
    caic_real dt_s;     /**< [s] sample period, > 0 */
} caic_pid_cfg;

typedef struct {
    caic_real i_term;   /**< [out] integrator */
    caic_real d_term;   /**< [out] filtered derivative term */
    caic_real y_prev;   /**< [N] last measurement */
    caic_real out;      /**< [out] last output */
} caic_pid_slot;

typedef struct {
    caic_pid_cfg cfg;
    size_t n;
    caic_pid_slot *buf;  /**< 2*n slots, caller-owned */
    unsigned cur;
    unsigned primed;     /**< 1 once a measurement has been seen */
    caic_real ki_dt;     /**< derived: ki * dt_s */
    caic_real d_a;       /**< derived: tau/(tau + dt) */
    caic_real d_b;       /**< derived: kd/(tau + dt) */
} caic_pid;

/** Check a config without touching any state; CAIC_ERR_PID_* or CAIC_ERR_DT names the bad field. */
caic_status caic_pid_check(const caic_pid_cfg *cfg);

/** Validate cfg and set up a bank of n on buf (2*n slots), reset. On error *s is unchanged. */
caic_status caic_pid_init(caic_pid *s, const caic_pid_cfg *cfg, size_t n, caic_pid_slot *buf);

/** Zero integrators, derivative filters and outputs; the next sample is again a first one. */
void caic_pid_reset(caic_pid *s);

/**
 * One sample for all n: out[i] from setpoint[i], measured[i] and, if saturated is not NULL, the
 * downstream saturation flag saturated[i] (non-zero: saturated). On error out[] holds the last
 * outputs and the state is unchanged.
 */
caic_status caic_pid_step(caic_pid *s, const caic_real *setpoint, const caic_real *measured,
                          const uint8_t *saturated, caic_real *out);

/**
 * caic_pid_step with a feedforward ff[i] [out] added to each output inside the limits: the
 * output is kp*e + integrator + derivative + ff, clamped, and the anti-windup rule applies to that
 * whole command. ff == NULL is caic_pid_step; a non-finite ff[i] is CAIC_ERR_NONFINITE.
 */
caic_status caic_pid_step_ff(caic_pid *s, const caic_real *setpoint, const caic_real *measured,
                             const caic_real *ff, const uint8_t *saturated, caic_real *out);

/** A copy of the n integrator terms [out] into i_term[n]. */
caic_status caic_pid_integrators(const caic_pid *s, caic_real *i_term);

#ifdef __cplusplus
}
#endif

#endif /* CAIC_PID_H */
