"""The emulated drives' clock (firmware_sim.bus_drives.BusDrives, issue 20): in lock-step every timer a
drive keeps counts the plant's time, so the host's thread pausing (its heartbeat thread still
sending) changes nothing; on the wall clock a frame counts as come when it came off the bus; and
each drive answers SYNC whatever the others' NMT state."""
import itertools
import time

import can
import canopen
import numpy as np
import pytest

from caic.run_file import load_run
from caic.drivers import VELOCITY
from caic.drivers.can402 import CanLink
from caic.drivers.epos4 import Epos4Link
from caic.experiments import hardware
from caic.experiments.section6 import DEFAULT_RIG, RIGS, Scenario, load
from firmware_sim import boards as boards_module
from firmware_sim.boards import EmulatedBoards, arrival
from firmware_sim.epos4 import EmulatedEpos4
from firmware_sim.rig import Rig
from rigs import NODE_IDS

PLANT = load(DEFAULT_RIG).plant()
_channels = itertools.count()


def _run(run_file: str, pause_s: float, monkeypatch):
    """A 2 s lock-step run of run_file whose host thread sleeps pause_s right after the first
    tracking cycle (in the progress observer); the run and the emulated drives it ran."""
    made = []
    start = boards_module.BusDrives.start

    def recording_start(self):
        made.append(self)
        start(self)
    monkeypatch.setattr(boards_module.BusDrives, "start", recording_start)

    def progress(t, duration):
        if t == 0.0:
            time.sleep(pause_s)
    rf = load_run(RIGS / run_file)
    run, doc = hardware.run(rf, Scenario(rf.run.mode, 2.0), lockstep=True, progress=progress)
    assert len(made) == 1
    return run, doc, made[0]


@pytest.mark.parametrize("run_file", ["run_epos4.toml", "run_virtual.toml"])
def test_a_host_thread_paused_in_lock_step_leaves_the_run_as_it_was(run_file, monkeypatch):
    """0.6 s of pause, longer than the EPOS4s' consumer time (150 ms), the project boards' RPDO
    timeout (100 ms) and the host's own heartbeat timeout (0.5 s), while the host's and the drives'
    heartbeat threads go on sending: the run completes with every figure and every sample of the
    unpaused run's, and no drive's timer ran out."""
    plain, plain_doc, _ = _run(run_file, 0.0, monkeypatch)
    paused, paused_doc, drives = _run(run_file, 0.6, monkeypatch)
    assert paused.ended.how == plain.ended.how == "completed"
    if isinstance(drives, EmulatedEpos4):
        assert drives.heartbeat_reaction == [None] * 3
    else:
        assert drives.quick_stop_delay == [None] * 3
    wall = {"realtime_factor", "wall_time_s"}
    # the buses' measured traffic counts the heartbeats, which threads send on the wall clock (a
    # pause adds some): the cycle's own frames and periods are the same, the load nearly
    measured = [[b.pop("measured") for b in doc["link"]["buses"]] for doc in (paused_doc, plain_doc)]
    for a, b in zip(*measured):
        assert (a["periods"], a["rpdos_after_sync"], a["rpdo_first_to_last_ms_max"]) == \
            (b["periods"], b["rpdos_after_sync"], b["rpdo_first_to_last_ms_max"])
        assert a["load_mean"] == pytest.approx(b["load_mean"], rel=0.05)
    assert {k: v for k, v in paused_doc.items() if k not in wall} == \
        {k: v for k, v in plain_doc.items() if k not in wall}
    assert paused.columns.keys() == plain.columns.keys()
    for key, values in plain.columns.items():
        np.testing.assert_array_equal(paused.columns[key], values, err_msg=key)


def test_in_lock_step_the_rpdo_watchdog_counts_the_plants_time():
    """The project's CiA 402 boards, lock-step: no RPDO and no SYNC for 0.3 s of wall time (past
    the 100 ms of 0x2103) and nothing happens, the plant standing still; SYNCs without RPDOs and
    each board quick-stops once 100 ms of the plant's time have passed since its last RPDO."""
    channel = f"caic-clock-{next(_channels)}"
    rig = Rig(PLANT)
    net = canopen.Network(can.Bus(interface="virtual", channel=channel))
    boards = EmulatedBoards(rig, net, node_ids=NODE_IDS)
    boards.start()
    link = CanLink(can.Bus(interface="virtual", channel=channel), node_ids=NODE_IDS, rpdo_timeout_ms=100)
    try:
        link.open()
        link.write(np.zeros(3))
        link.read(0.5)
        time.sleep(0.3)
        assert boards.states() == ["OPERATION ENABLED"] * 3
        assert boards.quick_stop_delay == [None] * 3
        syncs = 0
        while boards.states() != ["QUICK STOP ACTIVE"] * 3 and syncs < 30:
            link.network.sync.transmit()
            syncs += 1
            time.sleep(0.012)
        assert boards.states() == ["QUICK STOP ACTIVE"] * 3
        for delay in boards.quick_stop_delay:
            assert 0.1 <= delay <= 0.11 + 1e-9   # [s] of the plant's time
        assert 10 <= syncs <= 11
    finally:
        try:
            link.close()
        except Exception:
            pass
        boards.stop()
        net.disconnect()


def test_one_epos4_out_of_operational_leaves_the_others_answering_sync():
    """Drive 2 back in PRE-OPERATIONAL (as after a reset) mid-run: at the next SYNC drives 1 and
    3 still take their RPDO and send TPDO1, drive 2 sends nothing, and the plant runs its period."""
    channel = f"caic-clock-{next(_channels)}"
    rig = Rig(PLANT)
    net = canopen.Network(can.Bus(interface="virtual", channel=channel))
    drives = EmulatedEpos4(rig, net, node_ids=NODE_IDS)
    drives.start()
    sniffer = can.Bus(interface="virtual", channel=channel)
    e = load_run(RIGS / "run_epos4.toml").link.epos4
    host = Epos4Link(can.Bus(interface="virtual", channel=channel), node_ids=NODE_IDS, mode=e.mode, m_per_count=e.m_per_count,
                     tension_N_per_mV=e.tension_N_per_mV, full_scale_rpm=e.full_scale_rpm,
                     torque_full_scale_mNm=e.torque_full_scale_mNm)
    try:
        host.open()
        for _ in range(3):
            host.write(np.zeros(3), VELOCITY)
            host.read(0.5)
        drives.nodes[1].nmt.state = "PRE-OPERATIONAL"
        time.sleep(0.05)
        while sniffer.recv(0) is not None:
            pass
        t0 = rig.time
        host.write(np.full(3, 0.01), VELOCITY)
        time.sleep(0.1)
        tpdo1 = set()
        while (msg := sniffer.recv(0)) is not None:
            if 0x181 <= msg.arbitration_id <= 0x183:
                tpdo1.add(msg.arbitration_id - 0x180)
        assert tpdo1 == {1, 3}
        assert rig.time == pytest.approx(t0 + PLANT.plant.control_period_s)
        assert drives.states() == ["OPERATION ENABLED"] * 3
        rpm = int(round(0.01 * e.full_scale_rpm))
        assert [v[(0x60FF, 0)] for v in drives.values] == [rpm, 0, rpm]   # drive 2 took no RPDO
    finally:
        try:
            host.close()
        except Exception:
            pass
        drives.stop()
        net.disconnect()
        sniffer.shutdown()


def test_a_frame_counts_as_come_when_it_came_off_the_bus():
    """Wall clock: python-can's receive timestamp (time.time()) dates the frame, however late it
    is handled; a timestamp on no clock of this machine (none, a device's uptime, the future)
    counts as now."""
    now = time.monotonic()
    assert arrival(time.time() - 0.2) == pytest.approx(now - 0.2, abs=0.02)
    for stamp in (None, 0.0, 1234.5, time.time() + 60.0):
        assert arrival(stamp) == pytest.approx(time.monotonic(), abs=0.02)


def test_the_epos4_host_sends_its_heartbeat_from_its_cycle_too():
    """host_heartbeat_ms (50) of cycle time (10 ms a write): with the heartbeat thread stopped,
    ten writes put exactly two heartbeats (0x77F, OPERATIONAL) on the bus, each before its
    write's SYNC, so a drive counting the plant's time hears the host at its period whatever the
    plant's speed."""
    channel = f"caic-clock-{next(_channels)}"
    rig = Rig(PLANT)
    net = canopen.Network(can.Bus(interface="virtual", channel=channel))
    drives = EmulatedEpos4(rig, net, node_ids=NODE_IDS)
    drives.start()
    e = load_run(RIGS / "run_epos4.toml").link.epos4
    host = Epos4Link(can.Bus(interface="virtual", channel=channel), node_ids=NODE_IDS, mode=e.mode, m_per_count=e.m_per_count,
                     tension_N_per_mV=e.tension_N_per_mV, full_scale_rpm=e.full_scale_rpm,
                     torque_full_scale_mNm=e.torque_full_scale_mNm)
    sniffer = None
    try:
        host.open()
        host.read(0.5)
        host._heartbeat.stop()
        time.sleep(0.06)
        sniffer = can.Bus(interface="virtual", channel=channel)
        for _ in range(10):
            host.write(np.zeros(3), VELOCITY)
            host.read(0.5)
        ids = []
        while (msg := sniffer.recv(0)) is not None:
            if msg.arbitration_id in (0x77F, 0x80):
                ids.append((msg.arbitration_id, bytes(msg.data)))
        beats = [k for k, x in enumerate(ids) if x == (0x77F, b"\x05")]
        assert len(beats) == 2 and ids.count((0x80, b"")) == 10
        assert all(ids[k + 1][0] == 0x80 for k in beats)
        assert drives.heartbeat_reaction == [None] * 3
    finally:
        try:
            host.close()
        except Exception:
            pass
        drives.stop()
        net.disconnect()
        if sniffer is not None:
            sniffer.shutdown()
