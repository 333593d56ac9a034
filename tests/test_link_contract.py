"""The Link contract (caic.drivers.Link), held by every link the project ships: the plant in this
process (DirectLink), the emulated CiA 402 boards and EPOS4s on CAN in lock-step (a LockStep over
the CanLink or Epos4Link: the drives run in this thread before each read), the serial board.

- a read after a read, with no write between, returns the same sample: the feedback is the
  sensors at the period's sampling instant (a SYNC, a command frame), not a new draw;
- a write, before a read or after one, is what the drives apply over the next period, and the read
  after it is the next period's sample;
- a read that fails (FeedbackTimeout: nothing arrived) leaves the link as it was: the next write
  and read go on as if it had not happened.
"""
import contextlib

import numpy as np
import pytest

from caic.drivers import DUTY, FeedbackTimeout, LockStep
from caic.experiments import section6
from caic.experiments.hardware import connect
from caic.run_file import load_run
from firmware_sim.direct import DirectLink
from firmware_sim.rig import Rig

RIGS = section6.DEFAULT_RIG.parent


@contextlib.contextmanager
def direct():
    setup = section6.load(section6.DEFAULT_RIG)
    link = DirectLink(Rig(setup.plant()))
    link.open()
    yield link, None
    link.close()


@contextlib.contextmanager
def from_run_file(name):
    rf = load_run(RIGS / name)
    setup = section6.load(rf.rig_path)
    with connect(rf, setup) as conn:   # lock-step: emulated CAN drives run in this thread (LockStep)
        link = conn.link
        link.open()
        try:
            yield link, conn.rig
        finally:
            link.close()


LINKS = {"direct": direct, "can boards": lambda: from_run_file("run_virtual.toml"),
         "epos4": lambda: from_run_file("run_epos4.toml"), "serial": lambda: from_run_file("run_serial.toml")}


def _same(a, b) -> bool:
    return (np.array_equal(a.counts, b.counts) and np.array_equal(a.tension_N, b.tension_N)
            and tuple(a.status) == tuple(b.status))


def _hold(link) -> np.ndarray:
    """A command that keeps the drives where they are, in the link's own kind."""
    return np.zeros(link.n)


@pytest.mark.parametrize("name", sorted(LINKS))
def test_every_link_keeps_the_contract(name):
    with LINKS[name]() as (link, _):
        kind = link.command
        assert isinstance(link, LockStep) == (name in ("can boards", "epos4"))
        link.write(_hold(link), kind)              # a write before any read: taken
        first = link.read(1.0)
        again = link.read(1.0)                     # a read after a read: the same sample
        assert _same(first, again), f"{name}: a second read drew a new sample"
        # a period with the cables wound in moves the encoders: the next read is the next sample
        for _ in range(5):
            link.write(np.full(link.n, 0.3 if kind == DUTY else 0.2), kind)
            nxt = link.read(1.0)
        assert not np.array_equal(nxt.counts, first.counts), f"{name}: five periods moved no encoder"
        assert _same(nxt, link.read(1.0))


@pytest.mark.parametrize("name", ["can boards", "epos4"])
def test_a_read_that_times_out_leaves_the_link_as_it_was(name):
    """The drives fall silent for a period (the LockStep's own link read, so nothing runs the
    drives and no one processes the SYNC): the read raises FeedbackTimeout; once they answer
    again the next write and read go on, with the sample of the drives' own latest SYNC and
    every drive still enabled."""
    with LINKS[name]() as (link, rig):
        kind = link.command
        link.write(_hold(link), kind)
        before = link.read(1.0)
        t0 = rig.time
        link.link.write(_hold(link), kind)
        with pytest.raises(FeedbackTimeout):
            link.link.read(0.05)
        assert rig.time == t0   # the plant did not move while nothing ran it
        link.write(_hold(link), kind)
        fb = link.read(1.0)
        assert rig.time > t0 and all(s == "OPERATION ENABLED" for s in fb.status)
        assert _same(fb, link.read(1.0)) and len(fb.counts) == len(before.counts)


class _Drives:
    """What LockStep runs, recorded: detach, pump, attach."""

    def __init__(self, calls):
        self.calls = calls

    def detach(self):
        self.calls.append("detach")

    def pump(self):
        self.calls.append("pump")

    def attach(self):
        self.calls.append("attach")


class _Recorded(DirectLink):
    def __init__(self, rig, calls, fail_open=False):
        super().__init__(rig)
        self.calls, self.fail_open = calls, fail_open

    def on_cycle_clock(self, on):
        self.calls.append(f"cycle clock {on}")

    def open(self):
        if self.fail_open:
            raise FeedbackTimeout("no drive answered")
        super().open()
        self.calls.append("open")

    def _receive(self, wait_s):
        self.calls.append("receive")
        return super()._receive(wait_s)

    def close(self):
        self.calls.append("close")
        super().close()


def test_lockstep_runs_the_drives_before_each_look_and_hands_them_back_at_close():
    calls = []
    link = LockStep(_Recorded(Rig(section6.load(section6.DEFAULT_RIG).plant()), calls), _Drives(calls))
    with link:
        assert calls == ["open", "cycle clock True", "detach"]
        link.write(np.zeros(link.n), link.command)
        link.read(1.0)
        link.read(1.0)
    assert calls[3:] == ["pump", "receive", "pump", "receive", "cycle clock False", "attach", "close"]


def test_a_lockstep_whose_link_did_not_open_closes_it_and_leaves_the_drives_attached():
    calls = []
    link = LockStep(_Recorded(Rig(section6.load(section6.DEFAULT_RIG).plant()), calls, fail_open=True),
                    _Drives(calls))
    with pytest.raises(FeedbackTimeout):
        link.open()
    link.close()
    assert calls == ["close"]
