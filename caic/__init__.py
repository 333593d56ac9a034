"""caic: Coordinated Adaptive Impedance Control for redundantly actuated cable-driven mechanisms.

The laws are portable C99 (csrc/); these classes are thin wrappers that make one C call per
control cycle for a whole bank of actuators.
"""
from caic.aic import AIC, AICParams
from caic.coord import CAIC, CAICOutput
from caic.errors import CaicError, ConfigError, NonFiniteError
from caic.kin import Chain, Segment
from caic.pid import ForcePID, PIDParams

__all__ = ["AIC", "AICParams", "ForcePID", "PIDParams", "CAIC", "CAICOutput", "Chain", "Segment",
           "CaicError", "ConfigError", "NonFiniteError"]
__version__ = "0.1.0"
