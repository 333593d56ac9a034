"""Links to motor boards: one small interface per control cycle, read the feedback, write the
commands. Implementations: caic.drivers.can402 (CiA 402 drives through canopen on python-can) and
caic.drivers.serial_link (the COBS board protocol over pyserial); firmware_sim.direct.DirectLink
drives the plant in-process the same way; LinkGroup is several links as one and LockStep a link
whose emulated drives run in the cycle's own thread. The drivers know the wire (caic.protocol),
not the plant and not the controller."""
from __future__ import annotations

import time
from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from caic.protocol import TENSION_LOOPS


# what a command is (Link.write's kind): the motor's duty, or a tension set-point [N] for a board
# that runs the force loop itself (force_loop "board"), with one of its two loops: the tracking
# loop (TENSION, the preset's force PID) or the calibration loop (PRETENSION). Through a servo
# drive (an EPOS4) the host's force loop commands the drive's own loop instead of a duty, in the
# same normalised unit so that one preset's structure serves every drive: VELOCITY (CSV) 1.0 is
# the speed the unloaded motor reaches on full supply voltage (V / Ke), TORQUE (CST) 1.0 the
# torque the stalled motor gives on it (Kt V / R): what a duty of 1.0 gives at those two extremes.
DUTY = "duty"
VELOCITY, TORQUE = "velocity", "torque"
TENSION, PRETENSION = TENSION_LOOPS
COMMANDS = (DUTY, VELOCITY, TORQUE, TENSION, PRETENSION)
HOST_COMMANDS = (DUTY, VELOCITY, TORQUE)   # what a host-side force loop can write (Link.command)
FORCE_LOOPS = ("host", "board")   # where the force loop runs: the host (duty out) or each board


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
    feedback of the last cycle and `write` this cycle's commands; `close` stops them safely.

    `read` owns the deadline, as python-can's `recv` does over `_recv_internal`: it calls the
    link's `_receive(wait_s)` until the feedback is complete or the deadline passes, and then
    looks once more without waiting (feedback that arrived while this process was held up is not
    missing) before raising what `_timed_out` gives.

    The contract every link keeps (tests/test_link_contract.py runs it on each):
    - a read after a read, with no write between, returns the same sample: the sensors at the
      period's sampling instant (the SYNC, the command frame), never a new draw;
    - a write, before any read or after one, is what the drives apply over the next period; the
      read after it is that period's sample;
    - a read that raises FeedbackTimeout (nothing complete arrived) leaves the link as it was: the
      next write and read go on; a LinkError is final (the drives are stopped, the link closed).
    """

    n: int              # actuators
    m_per_count: float  # [m] cable travel per encoder count: a float, or (n,) when drives differ
    # "host": write takes duties only; "board": the boards run the force loop and write takes
    # tension set-points too (kind TENSION), the pid mode's duties still go through
    force_loop: str = "host"
    # what the host's own loops write: DUTY (an H-bridge), VELOCITY or TORQUE (a servo drive in
    # CSV or CST, normalised as above)
    command: str = DUTY

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def _receive(self, wait_s: float) -> Feedback | None:
        """This cycle's feedback once it is complete, waiting at most wait_s (0: only what has
        arrived); None when it is not complete yet. Raises LinkError for a failed link."""

    def _timed_out(self, timeout_s: float) -> LinkError:
        """The error for a cycle whose feedback did not arrive in timeout_s (a link may first
        check whether a fault explains it, and raise that instead)."""
        return FeedbackTimeout(f"no feedback within {timeout_s * 1e3:.0f} ms")

    def read(self, timeout: float) -> Feedback:
        """This cycle's feedback, waiting up to timeout [s]; FeedbackTimeout past it."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            fb = self._receive(left)
            if fb is not None:
                return fb
        fb = self._receive(0.0)   # past the deadline: one look at what has arrived meanwhile
        if fb is not None:
            return fb
        raise self._timed_out(timeout)

    @abstractmethod
    def write(self, cmd, kind: str = DUTY) -> None:
        """This cycle's commands: duties in [-1, 1] (kind DUTY; a servo drive's normalised velocity
        or torque, the link's `command`) or, with force_loop "board", tension set-points [N]
        (kind TENSION)."""

    def _kind(self, kind: str) -> str:
        """kind, checked against what this link takes (ValueError otherwise)."""
        if kind == self.command or (kind in (TENSION, PRETENSION) and self.force_loop == "board"):
            return kind
        raise ValueError(f"command kind {kind!r}: this link takes "
                         f"{self.command}{' or tension' if self.force_loop == 'board' else ''} commands")

    @abstractmethod
    def close(self) -> None: ...

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc):
        self.close()


class LinkGroup(Link):
    """Several links side by side as one, each over its own consecutive actuators (a snake's
    cables over several serial boards of up to 16 actuators each): `write` splits the commands,
    `read` completes when every link's feedback of the cycle is in (the deadline is the group's),
    `close` closes every link even if one fails."""

    def __init__(self, links):
        self.links = list(links)
        if not self.links:
            raise ValueError("links: one or more")
        for attr in ("force_loop", "command"):
            if len({getattr(x, attr) for x in self.links}) != 1:
                raise ValueError(f"links: every link must have the same {attr}")
        self.force_loop, self.command = self.links[0].force_loop, self.links[0].command
        self.n = sum(x.n for x in self.links)
        self._cuts = np.cumsum([0] + [x.n for x in self.links])
        self._got = [None] * len(self.links)

    @property
    def m_per_count(self):
        per = [np.broadcast_to(np.asarray(x.m_per_count, dtype=float), (x.n,)) for x in self.links]
        allm = np.concatenate(per)
        return float(allm[0]) if np.all(allm == allm[0]) else allm

    def open(self) -> None:
        for x in self.links:
            x.open()
        self._got = [None] * len(self.links)

    def write(self, cmd, kind: str = DUTY) -> None:
        kind = self._kind(kind)
        cmd = np.asarray(cmd, dtype=float)
        self._got = [None] * len(self.links)
        for x, a, b in zip(self.links, self._cuts[:-1], self._cuts[1:]):
            x.write(cmd[a:b], kind)

    def _receive(self, wait_s: float) -> Feedback | None:
        for i, x in enumerate(self.links):
            if self._got[i] is None:
                self._got[i] = x._receive(wait_s if all(g is None for g in self._got[:i]) else 0.0)
        if any(g is None for g in self._got):
            return None
        return Feedback(np.concatenate([g.counts for g in self._got]),
                        np.concatenate([g.tension_N for g in self._got]),
                        tuple(s for g in self._got for s in g.status))

    def _timed_out(self, timeout_s: float) -> LinkError:
        i = next(k for k, g in enumerate(self._got) if g is None)
        err = self.links[i]._timed_out(timeout_s)
        return type(err)(f"link {i + 1} of {len(self.links)} (actuators {self._cuts[i] + 1}-{self._cuts[i + 1]}): {err}")

    @property
    def rx(self):
        """The links' receive counters, summed (where they have them)."""
        total = {}
        for x in self.links:
            for k, v in getattr(getattr(x, "rx", None), "counters", {}).items():
                total[k] = total.get(k, 0) + v
        return _Counters(total)

    def close(self) -> None:
        errors = []
        for x in self.links:
            try:
                x.close()
            except Exception as exc:   # noqa: BLE001 - every link is closed, the first failure raised
                errors.append(exc)
        if errors:
            raise errors[0]


class LockStep(Link):
    """A link in lock-step with drives that run in this thread (`caic run --lockstep` with the
    drives emulated in this process): before each look at the bus the drives handle what the
    link sent them (its RPDOs and SYNC: they latch, sample, answer and run the plant one period),
    so a cycle needs no other thread, and the bus carries the same frames every run.

    drives: what runs them, as firmware_sim's emulated drives do: `detach()` takes them off their
    reader thread (from then `pump()` handles every frame queued for them, in the caller's
    thread), `attach()` gives them it back. `open` opens the link on the drives' threads (its
    bring-up times its SDOs and state changes on the wall clock), then puts the link's own timers
    on the cycles' time (`on_cycle_clock`, where the link has them) and detaches the drives;
    `close` undoes both and closes the link, whether or not `open` got that far. The contract is
    the wrapped link's: a read runs the drives, then looks at what they answered (one pump a
    look: the drives answer within it, and a link sends them nothing while it reads)."""

    def __init__(self, link: Link, drives):
        self.link, self.drives = link, drives
        self._on_cycle_clock = getattr(link, "on_cycle_clock", None)
        self._detached = False

    n = property(lambda self: self.link.n)
    m_per_count = property(lambda self: self.link.m_per_count)
    force_loop = property(lambda self: self.link.force_loop)
    command = property(lambda self: self.link.command)

    def open(self) -> None:
        self.link.open()
        if self._on_cycle_clock is not None:
            self._on_cycle_clock(True)
        self._detached = True
        self.drives.detach()

    def write(self, cmd, kind: str = DUTY) -> None:
        self.link.write(cmd, kind)

    def _receive(self, wait_s: float) -> Feedback | None:
        self.drives.pump()
        return self.link._receive(wait_s)

    def _timed_out(self, timeout_s: float) -> LinkError:
        return self.link._timed_out(timeout_s)

    def close(self) -> None:
        try:
            if self._detached:
                self._detached = False
                if self._on_cycle_clock is not None:
                    self._on_cycle_clock(False)
                self.drives.attach()
        finally:
            self.link.close()


class _Counters(NamedTuple):
    counters: dict
