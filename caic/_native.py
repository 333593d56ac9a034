"""The one module that imports the compiled core; everything else goes through it."""
from __future__ import annotations

import numpy as np

from caic._caic import ffi, lib
from caic.errors import CaicError, ConfigError, NonFiniteError

__all__ = ["ffi", "lib", "check", "as_vector", "dptr"]

_CONFIG = {
    lib.CAIC_ERR_COUNT, lib.CAIC_ERR_DT,
    lib.CAIC_ERR_AIC_K, lib.CAIC_ERR_AIC_KBAR, lib.CAIC_ERR_AIC_DBAR, lib.CAIC_ERR_AIC_GAMMA1,
    lib.CAIC_ERR_AIC_GAMMA2, lib.CAIC_ERR_AIC_W0,
    lib.CAIC_ERR_PID_KP, lib.CAIC_ERR_PID_KI, lib.CAIC_ERR_PID_KD, lib.CAIC_ERR_PID_TAU_D,
    lib.CAIC_ERR_PID_OUT_MIN, lib.CAIC_ERR_PID_OUT_MAX,
}


def check(status: int, inputs: dict | None = None) -> None:
    """Raise the exception for a C status (nothing for CAIC_OK).

    On CAIC_ERR_NONFINITE, `inputs` (name -> array) lets the message name the first bad element.
    """
    if status == lib.CAIC_OK:
        return
    text = ffi.string(lib.caic_status_str(status)).decode()
    if status in _CONFIG:
        raise ConfigError(text)
    if status == lib.CAIC_ERR_NONFINITE:
        for name, arr in (inputs or {}).items():
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                i = int(bad[0])
                raise NonFiniteError(f"{name}[{i}] is {arr.flat[i]}; the state is unchanged")
        raise NonFiniteError(f"{text}; the state is unchanged")
    if status == lib.CAIC_ERR_OVERFLOW:
        raise NonFiniteError(f"{text}; the state is unchanged")
    raise CaicError(text)


def dptr(arr: np.ndarray):
    """A `double *` onto a C-contiguous float64 array, without a copy."""
    return ffi.from_buffer("double[]", arr)


def as_vector(name: str, x, n: int, scratch: np.ndarray, scratch_ptr):
    """(array, pointer) for an input that must be (n,) float64.

    A C-contiguous float64 (n,) array is used in place; anything else (scalars, lists, other dtypes
    or strides) is broadcast into the caller's scratch buffer. A shape that does not broadcast
    raises ValueError naming the argument.
    """
    if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (n,) and x.flags.c_contiguous:
        return x, ffi.from_buffer("double[]", x)
    try:
        scratch[...] = x
    except (ValueError, TypeError) as exc:
        shape = np.shape(x) if not isinstance(x, (str, bytes)) else "a string"
        raise ValueError(f"{name}: expected a number or shape ({n},), got {shape}") from exc
    return scratch, scratch_ptr
