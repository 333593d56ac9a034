"""The one module that imports the compiled core; everything else goes through it."""
from __future__ import annotations

import numpy as np

from caic._caic import ffi, lib
from caic.errors import CaicError, ConfigError, NonFiniteError

__all__ = ["ffi", "lib", "check", "dptr", "Vector"]

def check(status: int, inputs: dict | None = None) -> None:
    """Raise the exception for a C status (nothing for CAIC_OK).

    On CAIC_ERR_NONFINITE, `inputs` (name -> array) lets the message name the first bad element.
    """
    if status == lib.CAIC_OK:
        return
    text = ffi.string(lib.caic_status_str(status)).decode()
    if lib.caic_status_is_config(status):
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


_F64 = np.dtype(np.float64)


class Vector:
    """One (n,) float64 input of a C call, passed without copying where it can be.

    A C-contiguous float64 (n,) array is handed to C in place; the pointer made for the last such
    array is kept, so a caller that updates one measurement array in place each cycle pays for no
    conversion at all. Anything else (scalars, lists, other dtypes or strides) is broadcast into a
    scratch buffer owned here. A shape that does not broadcast raises ValueError naming the input.
    """

    __slots__ = ("name", "shape", "scratch", "scratch_ptr", "last", "last_ptr")

    def __init__(self, name: str, n: int):
        self.name = name
        self.shape = (n,)
        self.scratch = np.zeros(n)
        self.scratch_ptr = ffi.from_buffer("double[]", self.scratch)
        self.last = None
        self.last_ptr = None

    def pointer(self, x):
        """(array actually passed, its `double *`)."""
        if x is self.last:
            return x, self.last_ptr
        if (type(x) is np.ndarray and x.dtype is _F64 and x.shape == self.shape
                and x.flags.c_contiguous):
            self.last, self.last_ptr = x, ffi.from_buffer("double[]", x)
            return x, self.last_ptr
        try:
            self.scratch[...] = x
        except (ValueError, TypeError) as exc:
            shape = "a string" if isinstance(x, (str, bytes)) else np.shape(x)
            raise ValueError(f"{self.name}: expected a number or shape {self.shape}, "
                             f"got {shape}") from exc
        return self.scratch, self.scratch_ptr
