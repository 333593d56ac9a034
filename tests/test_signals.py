"""Signals are never lost: SIGINT and SIGTERM only set caic.stop's latch, and every phase of a
command honours it where an exception unwinds cleanly: start-up, bring-up, each control cycle,
the comparison runs. A run ends "interrupted" (130) or "terminated" (143) with the drives stopped
and what it recorded written; `caic hub` and `caic boards` exit with the same statuses after their
orderly shutdown. Each case is a real process sent a real signal."""
import gc
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from caic.runtime import EXIT
from caic.stop import STOP, Interrupted, Terminated

CAIC = [sys.executable, "-c", "import sys; from caic.cli import main; sys.exit(main())"]
SIGNALS = [(signal.SIGINT, "interrupted"), (signal.SIGTERM, "terminated")]


def _start(*args) -> subprocess.Popen:
    return subprocess.Popen(CAIC + [str(a) for a in args], stderr=subprocess.PIPE, text=True)


def _wait_for(p: subprocess.Popen, text: str) -> list:
    """The lines of p's stderr up to and including the first that holds text."""
    lines = []
    for line in p.stderr:
        lines.append(line)
        if text in line:
            return lines
    pytest.fail(f"{text!r} never came (exit {p.wait()}): {''.join(lines)}")


def _latch_installed(p: subprocess.Popen, timeout_s: float = 30.0) -> None:
    """Waits until p catches SIGTERM (the kernel's SigCgt mask), that is until main() has put the
    latch in: Python itself catches only SIGINT, so from here on p is in its start-up."""
    bit = 1 << (signal.SIGTERM - 1)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with open(f"/proc/{p.pid}/status") as fh:
            caught = next(int(line.split()[1], 16) for line in fh if line.startswith("SigCgt"))
        if caught & bit:
            return
        time.sleep(0.001)
    pytest.fail("the latch was never installed")


def _ended(p: subprocess.Popen, sig: int, timeout_s: float = 120.0) -> tuple:
    """p's exit status and the rest of its stderr after sig; a process that does not end fails."""
    p.send_signal(sig)
    try:
        rest = p.communicate(timeout=timeout_s)[1]
    except subprocess.TimeoutExpired:
        p.kill()
        pytest.fail(f"still running {timeout_s:g} s after signal {sig}: {p.communicate()[1]}")
    return p.returncode, rest


def _quick_stopped(log) -> set:
    """The drives (RPDO1 COB-IDs) that got the quick-stop controlword (0x0002) in a CAN log."""
    import can
    return {m.arbitration_id for m in can.LogReader(str(log))
            if 0x201 <= m.arbitration_id <= 0x203 and m.data[:2] == b"\x02\x00"}


# --- the latch itself -------------------------------------------------------------------------------
def test_a_signal_only_latches_and_the_next_check_raises_the_ending_it_names():
    # the handlers there before (Python's own; SIGINT ignored where the tests were started as a
    # background job of a shell without job control, which ignores it for them)
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    with STOP.installed():
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(3):   # the handler has run (the next bytecodes) and raised nothing
            pass
        assert STOP.how == "terminated" and STOP.event.is_set()
        os.kill(os.getpid(), signal.SIGINT)   # a second signal keeps the first ending
        assert STOP.how == "terminated" and STOP.count == 2
        with pytest.raises(Terminated):
            STOP.check()
    assert STOP.how is None   # cleared, and the handlers that were there back
    assert {sig: signal.getsignal(sig) for sig in before} == before


def test_a_signal_that_lands_inside_a_destructor_is_still_honoured_at_the_next_check():
    """The measured loss: the handler's exception landed in gc.collect() or a __del__, which
    swallow it. With the latch there is nothing to swallow."""
    class Sends:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGINT)

    with STOP.installed():
        x = Sends()
        x.cycle = x    # only a full collection frees it: the signal arrives inside gc.collect()
        del x
        gc.collect()
        assert STOP.how == "interrupted"
        with pytest.raises(Interrupted):
            STOP.check()


def test_while_raising_a_signal_raises_at_once_and_one_that_came_before_raises_on_entry():
    with STOP.installed():
        with pytest.raises(KeyboardInterrupt):
            with STOP.raising():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(1.0)   # interrupted at once
        with pytest.raises(KeyboardInterrupt):
            with STOP.raising():
                pytest.fail("entered with a signal pending")


# --- start-up ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sig, how", SIGNALS)
@pytest.mark.parametrize("command", [("run", "--lockstep", "--duration", "2"),
                                     ("sim", "rig", "--mode", "tension", "--duration", "2")])
def test_a_signal_during_start_up_ends_the_command_in_one_line_with_its_status(tmp_path, sig, how, command):
    p = _start(*command, "--out", tmp_path / "out")
    _latch_installed(p)   # the imports of numpy, the controller, MuJoCo, matplotlib are ahead
    status, err = _ended(p, sig)
    name = "caic " + " ".join(command[:2] if command[0] == "sim" else command[:1])
    assert status == EXIT[how], err
    assert f"{name}: {how}" in err and "Traceback" not in err, err
    assert not (tmp_path / "out" / "metrics.json").exists()   # nothing ran


# --- caic run: just after the drives are enabled (7 of 8 lost before) ---------------------------------
@pytest.mark.parametrize("sig, how", [SIGNALS[0]] * 3 + [SIGNALS[1]] * 3)
def test_a_signal_just_after_the_drives_are_enabled_stops_them_and_writes_the_run(tmp_path, sig, how):
    out, log = tmp_path / "out", tmp_path / "can.asc"
    p = _start("run", "--lockstep", "--duration", "4", "--out", out, "--can-log", log)
    _wait_for(p, "run: drives enabled")
    status, err = _ended(p, sig)
    assert status == EXIT[how], err
    assert "Exception ignored" not in err and "Traceback" not in err, err
    assert f"stopped ({how}: " in err and "everything up to it is written" in err, err
    ended = json.loads((out / "metrics.json").read_text())["ended"]
    assert ended["how"] == how and ended["exit_status"] == EXIT[how]
    assert ended["cycles"] < 300   # long before the 3 s pretension and 4 s run were over
    assert _quick_stopped(log) == {0x201, 0x202, 0x203}


@pytest.mark.parametrize("sig, how", SIGNALS)
@pytest.mark.parametrize("run_file", ["run_virtual.toml", "run_epos4.toml"])
def test_a_signal_during_bring_up_ends_it_at_its_next_step_with_the_drives_stopped(tmp_path, sig, how, run_file):
    """The status line before link.open, then about 0.5 s of SDO set-up and state changes, each
    step a safe point (caic.drivers.can402_bringup: BringUp._step, CanLink's)."""
    from caic.experiments.section6 import RIGS
    p = _start("run", "--config", RIGS / run_file, "--lockstep", "--duration", "2", "--out", tmp_path / "out")
    _wait_for(p, "lock-step, emulated boards")
    status, err = _ended(p, sig)
    assert status == EXIT[how] and "Traceback" not in err, err
    assert f"caic run: {how} during bring-up; the drives were stopped, nothing recorded" in err, err
    assert "drives enabled" not in err and not (tmp_path / "out" / "metrics.json").exists()


def test_a_second_ctrl_c_while_stopping_still_finishes_the_stop(tmp_path):
    out, log = tmp_path / "out", tmp_path / "can.asc"
    p = _start("run", "--lockstep", "--duration", "4", "--out", out, "--can-log", log)
    _wait_for(p, "run:   0.0 / 4 s")   # the experiment's first cycle, after the pretension
    p.send_signal(signal.SIGINT)
    time.sleep(0.02)
    status, err = _ended(p, signal.SIGINT)
    assert status == EXIT["interrupted"] and "Traceback" not in err, err
    assert json.loads((out / "metrics.json").read_text())["ended"]["how"] == "interrupted"
    assert _quick_stopped(log) == {0x201, 0x202, 0x203}


# --- caic sim rig: mid-run, and during the comparison run ----------------------------------------------
@pytest.mark.parametrize("sig, how", SIGNALS)
def test_a_signal_mid_run_of_the_simulated_rig_ends_it_between_cycles_and_writes_it(tmp_path, sig, how):
    out = tmp_path / "out"
    p = _start("sim", "rig", "--mode", "tension", "--duration", "50", "--out", out)
    _wait_for(p, "rig:   5.0 / 50 s")
    status, err = _ended(p, sig)
    assert status == EXIT[how] and "Traceback" not in err, err
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["ended"]["how"] == how and 5.0 <= doc["ended"]["at_s"] < 50.0
    rows = (out / "timeseries.csv").read_text().splitlines()
    assert float(rows[-1].split(",")[0]) == pytest.approx(doc["ended"]["at_s"], abs=0.011)


def test_a_signal_during_the_comparison_run_keeps_the_finished_run_and_says_so(tmp_path):
    out = tmp_path / "out"
    p = _start("sim", "rig", "--mode", "tension", "--duration", "50", "--baseline", "--out", out)
    _wait_for(p, "the same run without model error")
    status, err = _ended(p, signal.SIGINT)
    assert status == EXIT["interrupted"] and "Traceback" not in err, err
    assert "the comparison run without model error was stopped; this run is written without it" in err
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["ended"]["how"] == "completed" and doc["comparison_stopped"]["how"] == "interrupted"
    assert doc["baseline"] is None and "was stopped" in doc["missing"]["baseline"]
    rows = (out / "timeseries.csv").read_text().splitlines()
    assert float(rows[-1].split(",")[0]) == pytest.approx(49.99, abs=0.011)


# --- caic hub and caic boards --------------------------------------------------------------------------
@pytest.mark.parametrize("sig, how", SIGNALS)
def test_the_hub_exits_130_or_143_after_its_shutdown(sig, how):
    p = _start("hub", "--port", "0")
    _wait_for(p, "hub: socketcand protocol on")
    status, err = _ended(p, sig)
    assert status == EXIT[how] and f"caic hub: {how}" in err and "Traceback" not in err, err


@pytest.mark.parametrize("sig, how", SIGNALS)
def test_the_boards_exit_130_or_143_after_stopping_the_drives_and_writing_the_truth(tmp_path, sig, how):
    from test_can import _free_port, _run_file
    port = _free_port()
    run_file = _run_file(tmp_path / "hub.toml", f'interface = "socketcand"\nhost = "127.0.0.1"\n'
                                                f'port = {port}\nchannel = "caic"')
    hub = _start("hub", "--port", port)
    try:
        _wait_for(hub, "hub: socketcand protocol on")
        boards = _start("boards", "--config", run_file, "--out", tmp_path / "boards")
        _wait_for(boards, "waiting for the master")
        status, err = _ended(boards, sig)
        assert status == EXIT[how] and "Traceback" not in err, err
        assert "boards: 0 cycles, drive states" in err and f"caic boards: {how}" in err, err
        assert (tmp_path / "boards" / "timeseries.csv").read_text().startswith("sync,t,")
    finally:
        hub.terminate()
        hub.wait(timeout=30)
    assert hub.returncode == EXIT["terminated"]


def test_a_hub_shut_down_before_its_loop_starts_does_not_serve():
    """A signal between the hub's "ready" line and its loop was lost (the loop set itself
    running again): seen as a hub that served on after SIGINT, 1 run in 9."""
    import threading
    from firmware_sim.hub import Hub
    with Hub("127.0.0.1", 0) as hub:
        hub.shutdown()
        loop = threading.Thread(target=hub.serve_forever, kwargs={"poll_interval": 0.01}, daemon=True)
        loop.start()
        loop.join(timeout=10)
        assert not loop.is_alive()
