"""caic hub's bit rate and its load report: each channel a timed bus at the hub's bitrate, its
traffic counted and reported when its last client leaves."""
import subprocess
import sys
import threading
import time

import can
import pytest

from caic.protocol.canbits import frame_bits
from firmware_sim.hub import Hub

BITRATE = 125_000   # [bit/s] a CAN 2.0 rate well below the default, so a frame's time is long (~1 ms)


@pytest.fixture
def hub():
    reports = []
    h = Hub("127.0.0.1", 0, bitrate=BITRATE, report=reports.append)
    threading.Thread(target=h.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True).start()
    yield h, reports
    h.shutdown()
    time.sleep(0.1)
    h.close()


def test_a_channel_carries_frames_at_the_hubs_bitrate_and_reports_their_load_when_its_clients_leave(hub):
    h, reports = hub
    port = h.address[1]
    a = can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="t")
    b = can.Bus(interface="socketcand", host="127.0.0.1", port=port, channel="t")
    try:
        time.sleep(0.8)   # both handshakes done (firmware_sim.hub.HANDSHAKE_S)
        burst = [can.Message(arbitration_id=0x200 + nid, data=bytes([nid] * 8), is_extended_id=False)
                 for nid in (1, 2, 3)] + [can.Message(arbitration_id=0x80, data=b"", is_extended_id=False)]
        bursts = 5
        for _ in range(bursts):
            for msg in burst:
                a.send(msg)
            time.sleep(0.02)
        got = []
        until = time.monotonic() + 10.0
        while len(got) < 4 * bursts and time.monotonic() < until:
            msg = b.recv(0.5)
            if msg is not None:
                got.append(msg)
        assert len(got) == 4 * bursts
        # the frames of a burst follow each other by at least their own time on the wire at 125 kbit/s
        for k in range(1, 4):
            bits = frame_bits(got[k].arbitration_id, bytes(got[k].data), False)
            assert got[k].timestamp - got[k - 1].timestamp >= bits / BITRATE - 2e-6
        load = h.load(b"t")
        assert load["frames"] == 4 * bursts
        assert load["bits"] == bursts * sum(frame_bits(m.arbitration_id, bytes(m.data), False) for m in burst)
        # (1.0 where a burst queued right behind the last: its period is its own frames' time)
        assert load["periods"] == bursts - 1 and 0 < load["load_mean"] <= load["load_max"] <= 1.0 + 1e-9
    finally:
        a.shutdown()
        time.sleep(0.3)
        assert reports == []   # one client still on the channel: no report yet
        b.shutdown()
    until = time.monotonic() + 5.0
    while not reports and time.monotonic() < until:
        time.sleep(0.05)
    assert len(reports) == 1 and "channel t: measured load" in reports[0] and "at 125 kbit/s" in reports[0]
    assert f"({4 * bursts} frames)" in reports[0]
    assert h.buses[b"t"].stats.frames == 0   # counted again from the report on


def test_caic_hub_refuses_a_bitrate_no_can_bus_has():
    p = subprocess.run([sys.executable, "-c", "import sys; from caic.cli import main; sys.exit(main())",
                        "hub", "--port", "0", "--bitrate", "2000000"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--bitrate must be in 10000..1000000" in p.stderr


def test_caic_hub_takes_a_bitrate_as_a_file_may_write_it():
    """--bitrate 1e6 is the 1 Mbit/s a run file's `bitrate = 1e6` is; 12.5 is no bit rate."""
    from caic.cli import build_parser
    assert build_parser().parse_args(["hub", "--bitrate", "1e6"]).bitrate == 1_000_000
    p = subprocess.run([sys.executable, "-c", "import sys; from caic.cli import main; sys.exit(main())",
                        "hub", "--port", "0", "--bitrate", "12.5"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--bitrate must be an integer, got '12.5'" in p.stderr
