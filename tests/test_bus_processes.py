"""Processes on one bus: a master that follows one killed mid-run, clients joining a busy hub,
two `caic boards` with the same node ids, a run file whose bus no other process can share."""
import itertools
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import can
import canopen
import numpy as np
import pytest

from caic.drivers.can402 import CanLink
from caic.experiments.section6 import DEFAULT_RIG, RIGS, load
from firmware_sim.boards import EmulatedBoards
from firmware_sim.boards_main import run as serve_boards
from firmware_sim.hub import Hub
from firmware_sim.rig import Rig
from rigs import NODE_IDS

SETUP = load(DEFAULT_RIG)
PLANT = SETUP.plant()
CAIC = [sys.executable, "-c", "import sys; from caic.cli import main; sys.exit(main())"]
_channels = itertools.count()


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _hub_run_file(path, port):
    text = (RIGS / "run_hub.toml").read_text()
    path.write_text(text.replace('rig = "caic2dof.toml"', f'rig = "{DEFAULT_RIG}"')
                    .replace("port = 29536", f"port = {port}"))
    return path


def _stop(p):
    if p is not None and p.poll() is None:
        p.terminate()
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(10)


@pytest.fixture(scope="module")
def hub_and_boards(tmp_path_factory):
    """`caic hub` and `caic boards` (run_hub.toml) in processes of their own."""
    d = tmp_path_factory.mktemp("bus")
    port = _free_port()
    run_file = _hub_run_file(d / "run_hub.toml", port)
    hub = subprocess.Popen(CAIC + ["hub", "--port", str(port)], stderr=subprocess.PIPE, text=True)
    boards = None
    try:
        assert "hub: socketcand" in hub.stderr.readline()
        boards = subprocess.Popen(CAIC + ["boards", "--config", str(run_file), "--out", str(d / "boards")],
                                  stderr=subprocess.PIPE, text=True)
        assert "waiting for the master" in boards.stderr.readline()
        yield run_file, d, boards
    finally:
        _stop(boards)
        _stop(hub)


# --- a master after one that was killed ----------------------------------------------------------

def test_a_run_after_one_killed_mid_run_brings_the_operational_drives_back_and_completes(hub_and_boards):
    run_file, d, _ = hub_and_boards
    killed = subprocess.Popen(CAIC + ["run", "--config", str(run_file), "--duration", "60",
                                      "--out", str(d / "killed")], stderr=subprocess.PIPE, text=True)
    try:
        for line in killed.stderr:
            if "drives enabled" in line:
                break
        else:
            pytest.fail(f"the first run ended before enabling the drives (exit {killed.wait()})")
        time.sleep(0.5)   # mid-run: the drives OPERATIONAL, in OPERATION ENABLED
        killed.send_signal(signal.SIGKILL)
        assert killed.wait(10) == -signal.SIGKILL
    finally:
        _stop(killed)
    r = subprocess.run(CAIC + ["run", "--config", str(run_file), "--lockstep", "--duration", "2",
                               "--out", str(d / "next")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "0x08000022" not in r.stderr and (d / "next" / "metrics.json").exists()


def _abandon(link):
    """The link's process dies: nothing is closed, nothing more is sent."""
    link._stop_reader()
    if getattr(link, "_heartbeat", None) is not None:
        link._heartbeat.stop()
    link.network.bus.shutdown()


def test_a_master_finding_drives_left_operational_sends_them_to_pre_operational_first():
    channel = f"caic-bus-test-{next(_channels)}"
    net = canopen.Network(can.Bus(interface="virtual", channel=channel))
    boards = EmulatedBoards(Rig(PLANT), net, node_ids=NODE_IDS)
    boards.start()
    try:
        first = CanLink(can.Bus(interface="virtual", channel=channel), node_ids=NODE_IDS, rpdo_timeout_ms=100)
        first.open()
        _abandon(first)
        assert [n.nmt.state for n in boards.nodes] == ["OPERATIONAL"] * 3
        second = CanLink(can.Bus(interface="virtual", channel=channel), node_ids=NODE_IDS, rpdo_timeout_ms=100)
        second.open()   # was: SdoAbortedError 0x08000022 downloading the PDO mapping
        try:
            assert boards.states() == ["OPERATION ENABLED"] * 3
            second.write(np.zeros(3))
            assert second.read(0.5).status == ("OPERATION ENABLED",) * 3
        finally:
            second.close()
    finally:
        boards.stop()
        net.disconnect()


def test_an_epos4_master_finding_drives_left_operational_brings_them_up():
    from tests.test_epos4 import _link
    from firmware_sim.epos4 import EmulatedEpos4
    channel = f"caic-bus-epos4-{next(_channels)}"
    net = canopen.Network(can.Bus(interface="virtual", channel=channel))
    drives = EmulatedEpos4(Rig(PLANT), net, node_ids=NODE_IDS)
    drives.start()
    try:
        first = _link(channel)
        first.open()
        _abandon(first)
        assert [n.nmt.state for n in drives.nodes] == ["OPERATIONAL"] * 3
        second = _link(channel)
        second.open()
        try:
            assert drives.states() == ["OPERATION ENABLED"] * 3
        finally:
            second.close()
    finally:
        drives.stop()
        net.disconnect()


# --- the hub's handshake while frames flow -------------------------------------------------------

@pytest.fixture
def busy_hub():
    """A hub on a free port and a sender on its channel "c" writing a frame every 0.2 ms."""
    hub = Hub("127.0.0.1", 0)
    threading.Thread(target=hub.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True).start()
    port = hub.address[1]
    sender = can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="c", tcp_tune=True)
    done = threading.Event()

    def flood():
        for k in itertools.count():
            if done.is_set():
                return
            sender.send(can.Message(arbitration_id=0x180 + k % 3, data=[k % 256], is_extended_id=False))
            time.sleep(0.0002)
    t = threading.Thread(target=flood, daemon=True)
    t.start()
    yield port
    done.set()
    t.join(2)
    sender.shutdown()
    hub.shutdown()
    time.sleep(0.1)
    hub.close()


def test_clients_joining_a_busy_hub_complete_the_handshake_and_then_hear_the_bus(busy_hub):
    """python-can's client reads each reply with one recv() and wants it alone (was: "Expected
    '< ok >' got: '< ok >< frame 283 ...'")."""
    for _ in range(15):
        listener = can.Bus(interface="socketcand", host="127.0.0.1", port=busy_hub, channel="c", tcp_tune=True)
        try:
            msg = listener.recv(5.0)   # a passive listener: frames come once its handshake time is over
            assert msg is not None and 0x180 <= msg.arbitration_id <= 0x182
        finally:
            listener.shutdown()


def test_the_hub_answers_the_handshake_alone_and_holds_frames_until_the_client_speaks(busy_hub):
    raw = socket.create_connection(("127.0.0.1", busy_hub))
    try:
        assert raw.recv(256) == b"< hi >"
        raw.sendall(b"< open c >")
        time.sleep(0.1)   # frames flow meanwhile: none to a client not in raw mode
        assert raw.recv(256) == b"< ok >"
        raw.sendall(b"< rawmode >")
        time.sleep(0.1)
        assert raw.recv(256) == b"< ok >"   # alone, though frames flowed while it waited
        raw.sendall(b"< echo >")   # it speaks after the handshake: the held frames and the rest follow
        text = b""
        while text.count(b"< frame") < 5:
            text += raw.recv(65536)
        assert text.startswith(b"< frame ") or text.startswith(b"< echo >")
    finally:
        raw.close()


# --- two `caic boards` with the same node ids ----------------------------------------------------

def test_a_second_boards_with_the_same_node_ids_is_refused_and_leaves_the_first_running(hub_and_boards, tmp_path):
    run_file, d, first = hub_and_boards
    truth = d / "boards" / "timeseries.csv"
    before = truth.stat().st_size
    r = subprocess.run(CAIC + ["boards", "--config", str(run_file), "--out", str(d / "boards")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 3
    err = r.stderr.strip().splitlines()
    # whichever of the shared ids' heartbeats it hears first (1, 2 or 3: under load not always node 1's)
    assert len(err) == 1 and re.search(r"node id [123] is already on the bus", err[0]) and "unique" in err[0]
    assert first.poll() is None and truth.stat().st_size >= before   # its truth file not truncated


def test_boards_that_hear_one_of_their_ids_after_starting_flag_it():
    """Two processes that start together both listen in silence; each then hears the other."""
    channel = f"caic-bus-dup-{next(_channels)}"
    nets = [canopen.Network(can.Bus(interface="virtual", channel=channel)) for _ in range(2)]
    a = EmulatedBoards(Rig(PLANT), nets[0], node_ids=(4, 5, 6))
    b = EmulatedBoards(Rig(PLANT), nets[1], node_ids=(7, 5, 8))
    try:
        assert a.listen(0.3) is None
        a.start()
        assert b.listen(0.5) == 5   # a's heartbeat on an id b owns
        b.start()
        deadline = time.monotonic() + 2.0
        while a.duplicate is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert a.duplicate == 5
    finally:
        for x, net in ((a, nets[0]), (b, nets[1])):
            x.stop()
            net.disconnect()


# --- a bus no other process can share -----------------------------------------------------------

def test_boards_refuse_a_run_file_whose_bus_is_process_local(tmp_path, capsys):
    assert serve_boards(RIGS / "run_virtual.toml", str(tmp_path / "b")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "run_virtual.toml: [link.bus] interface = 'virtual'" in err[0]
    assert not (tmp_path / "b").exists()


def test_boards_refuse_a_can_conf_naming_the_virtual_bus(tmp_path, capsys, monkeypatch):
    run_file = tmp_path / "run.toml"
    text = (RIGS / "run_hub.toml").read_text()
    run_file.write_text(text[:text.index("[link.bus]")].replace('rig = "caic2dof.toml"', f'rig = "{DEFAULT_RIG}"'))
    (tmp_path / "can.conf").write_text("[default]\ninterface = virtual\nchannel = x\n")
    for name in ("CAN_CONFIG", "CAN_INTERFACE", "CAN_CHANNEL"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))   # python-can reads ~/can.conf
    assert serve_boards(run_file, str(tmp_path / "b")) == 2
    assert "interface = 'virtual'" in capsys.readouterr().err
