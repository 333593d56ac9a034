/* The emulated boards' tension loops (firmware_sim/board_loop.py, TensionLoop.step), every looped
 * board of one plant in one call: each board keeps its own caic_pid (its own gains, its own state,
 * as each board's firmware does); this only saves the host the call per board per loop period. */
#ifndef BOARD_BANK_H
#define BOARD_BANK_H

#include <stddef.h>
#include <stdint.h>

#include "caic/caic_pid.h"

#ifdef __cplusplus
extern "C" {
#endif

/** For k = 0 .. count-1, board[k]'s loop: caic_pid_step_ff of loop[k] on set-point setpoint_N[board[k]]
 *  and measured codes[board[k]] * N_per_code, feedforward ff_duty_per_N[k] * set-point; its output into
 *  duty[board[k]]. A non-finite input holds the board's last output (0 if that is not finite), as
 *  TensionLoop.step does. */
void board_bank_step(caic_pid *const *loop, const int64_t *board, const double *ff_duty_per_N, size_t count,
                     const double *setpoint_N, const int64_t *codes, double N_per_code, double *duty);

#ifdef __cplusplus
}
#endif

#endif
