"""The exception hierarchy every C status is mapped into (see caic._native.check)."""


class CaicError(Exception):
    """Base of every error the caic core reports."""


class ConfigError(CaicError, ValueError):
    """A parameter is out of range; the message names the field. Nothing was changed."""


class NonFiniteError(CaicError, ValueError):
    """An input (or a result) is NaN or infinite; the controller state is as it was."""


class TargetError(CaicError, RuntimeError):
    """The target could not be started, stopped answering or answered what the protocol has not
    (caic.pil; raised by the runners registered in caic.targets too)."""
