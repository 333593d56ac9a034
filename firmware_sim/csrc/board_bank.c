/* See board_bank.h. */
#include "board_bank.h"

#include <math.h>

void board_bank_step(caic_pid *const *loop, const int64_t *board, const double *ff_duty_per_N, size_t count,
                     const double *setpoint_N, const int64_t *codes, double N_per_code, double *duty)
{
    for (size_t k = 0; k < count; ++k) {
        int64_t i = board[k];
        caic_real sp = setpoint_N[i], y = (double)codes[i] * N_per_code, ff = ff_duty_per_N[k] * sp, out = 0.0;
        caic_status st = caic_pid_step_ff(loop[k], &sp, &y, &ff, NULL, &out);
        duty[i] = (st != CAIC_OK && !isfinite(out)) ? 0.0 : out;
    }
}
