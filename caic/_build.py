"""cffi out-of-line API build of the C core (csrc/) as caic._caic; run by setup.py's cffi_modules.

The cdef below is the one hand-kept copy of the public C surface that Python sees; caic_real is
double here (the Python build never defines CAIC_REAL_FLOAT). cffi checks every declaration against
the real headers when it compiles the module.
"""
from cffi import FFI

CDEF = r"""
typedef double caic_real;

typedef enum {
    CAIC_OK = 0, CAIC_ERR_NULL = 1, CAIC_ERR_COUNT = 2, CAIC_ERR_NONFINITE = 3,
    CAIC_ERR_OVERFLOW = 4, CAIC_ERR_DT = 5,
    CAIC_ERR_AIC_K = 10, CAIC_ERR_AIC_KBAR = 11, CAIC_ERR_AIC_DBAR = 12, CAIC_ERR_AIC_GAMMA1 = 13,
    CAIC_ERR_AIC_GAMMA2 = 14, CAIC_ERR_AIC_W0 = 15,
    CAIC_ERR_PID_KP = 20, CAIC_ERR_PID_KI = 21, CAIC_ERR_PID_KD = 22, CAIC_ERR_PID_TAU_D = 23,
    CAIC_ERR_PID_OUT_MIN = 24, CAIC_ERR_PID_OUT_MAX = 25
} caic_status;

const char *caic_status_str(caic_status st);

typedef struct { caic_real k, Kbar, Dbar, gamma1, gamma2, dt_s; } caic_aic_cfg;
typedef struct { caic_real w[4]; caic_real wdot[4]; } caic_aic_slot;
typedef struct {
    caic_aic_cfg cfg; size_t n; caic_aic_slot *buf; unsigned cur; unsigned primed; caic_real half_dt;
} caic_aic;
caic_status caic_aic_check(const caic_aic_cfg *cfg);
caic_status caic_aic_init(caic_aic *s, const caic_aic_cfg *cfg, size_t n, caic_aic_slot *buf,
                          const caic_real *w0);
caic_status caic_aic_reset(caic_aic *s, const caic_real *w0);
caic_status caic_aic_law(const caic_aic *s, const caic_real *x1, const caic_real *x2, caic_real *u,
                         caic_real *wdot);
caic_status caic_aic_step(caic_aic *s, const caic_real *x1, const caic_real *x2, caic_real *u);

typedef struct { caic_real kp, ki, kd, tau_d_s, out_min, out_max, dt_s; } caic_pid_cfg;
typedef struct { caic_real i_term, d_term, y_prev, out; } caic_pid_slot;
typedef struct {
    caic_pid_cfg cfg; size_t n; caic_pid_slot *buf; unsigned cur; unsigned primed;
    caic_real ki_dt, d_a, d_b;
} caic_pid;
caic_status caic_pid_check(const caic_pid_cfg *cfg);
caic_status caic_pid_init(caic_pid *s, const caic_pid_cfg *cfg, size_t n, caic_pid_slot *buf);
void caic_pid_reset(caic_pid *s);
caic_status caic_pid_step(caic_pid *s, const caic_real *setpoint, const caic_real *measured,
                          const uint8_t *saturated, caic_real *out);
"""

SOURCES = ["csrc/src/caic_aic.c", "csrc/src/caic_pid.c", "csrc/src/caic_status.c"]

ffibuilder = FFI()
ffibuilder.cdef(CDEF)
ffibuilder.set_source(
    "caic._caic",
    '#include "caic/caic.h"',
    sources=SOURCES,
    include_dirs=["csrc/include"],
    extra_compile_args=["-std=c99"],
)

if __name__ == "__main__":
    ffibuilder.compile(verbose=True)
