"""Links to motor boards: one small interface per control cycle, read the feedback, write the
commands. Implementations: caic.drivers.can402 (CiA 402 drives through canopen on python-can) and
caic.drivers.serial_link (the COBS board protocol over pyserial). The drivers know the wire, not
the plant."""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np


class Feedback(NamedTuple):
    counts: np.ndarray     # (n,) int64 encoder counts
    tension_N: np.ndarray  # (n,) measured cable tension [N]
    status: tuple          # per actuator: the drive's state, e.g. 'OPERATION ENABLED'


def describe(exc: BaseException) -> str:
    """'Type: message' of what went wrong, in one line: the underlying error where a library
    wrapped it (python-can puts a traceback into some of its messages)."""
    cause = exc.__cause__ or exc
    text = str(cause).splitlines()[0] if str(cause) else ""
    return f"{type(cause).__name__}: {text}" if text else type(cause).__name__


class LinkError(RuntimeError):
    """The link or a drive failed; the message names the node (or port) and the code."""


class FeedbackTimeout(LinkError):
    """Not all feedback arrived before the cycle's deadline."""


class Link(ABC):
    """The controller's view of the boards: `open` brings them up, then per cycle `read` the
    feedback of the last cycle and `write` this cycle's commands; `close` stops them safely."""

    n: int
    m_per_count: float  # [m] cable travel per encoder count: a float, or (n,) when drives differ

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def read(self, timeout: float) -> Feedback: ...

    @abstractmethod
    def write(self, cmd) -> None: ...

    @abstractmethod
    def close(self) -> None: ...

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc):
        self.close()
