/* The MuJoCo plant's inner loop (firmware_sim/rig.py, Rig.advance) in C: MuJoCo's step in its two
 * halves with the guide holes' capstan slide between them (firmware_sim/rig_friction.py, Capstan),
 * a chunk of plant steps in one call. The emulated plant's code, not the controller's: it lives
 * beside the plant, built into the boards' extension (firmware_sim._board). */
#ifndef RIG_STEPS_H
#define RIG_STEPS_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/** One of MuJoCo's mj_step1, mj_passive, mj_step2 (mjModel *, mjData *), found at run time in the
 *  libmujoco that the mujoco package loaded: this source needs neither its headers nor its library. */
typedef void (*rig_mj_fn)(const void *m, void *d);

/** Each wire's two tendons (tendon c the nut's side, n + c the disc's side) and the state of the
 *  wire through the holes; every array is the caller's (numpy's or MuJoCo's, held across calls). */
typedef struct {
    size_t n;                   /**< cables */
    double EA_N;                /**< [N] the rope's axial stiffness */
    const double *ten_length;   /**< [m] mjData.ten_length, 2n (and more) */
    double *lengthspring;       /**< [m] mjModel.tendon_lengthspring, (ntendon, 2): column 1 written */
    double *stiffness;          /**< [N/m] mjModel.tendon_stiffness, 2n written */
    const double *rest_below;   /**< [m] n, the nut's side's rest length with nothing slid */
    const double *rest_above;   /**< [m] n, the disc's side's */
    const double *factor;       /**< n, e^(mu sum theta) of each wire's holes */
    const double *intact;       /**< n, 1, or 0 once the rope broke */
    double *slid;               /**< [m] n, wire slid from the nut's side to the disc's */
} rig_capstan;

/** The tendons' rest lengths and stiffnesses from the wire slid (Capstan.apply). */
void rig_capstan_apply(const rig_capstan *c);

/** The wire slid where the two sides' tensions have left the band [T_n / F, F T_n] (Capstan.slide);
 *  returns 1 when any wire slid (the tendons then applied), else 0 (nothing written). */
int rig_capstan_slide(const rig_capstan *c);

/** nstep plant steps: mj_step1, the slide (and mj_passive on the new rest lengths when a wire
 *  slid), mj_step2. Returns the number of steps at which a wire slid. */
size_t rig_steps(const rig_capstan *c, rig_mj_fn step1, rig_mj_fn passive, rig_mj_fn step2,
                 const void *m, void *d, size_t nstep);

#ifdef __cplusplus
}
#endif

#endif
