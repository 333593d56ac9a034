"""A bus across processes without the hub: python-can's udp_multicast interface as caic opens it
(caic.drivers.multicast, firmware_sim/rigs/run_multicast.toml)."""
import pathlib
import socket
import subprocess
import sys

import can
import pytest

from caic.drivers import LinkError
from caic.drivers.can402 import open_bus
from caic.experiments.section6 import RIGS

BENCH = pathlib.Path(__file__).resolve().parent.parent / "bench"
sys.path.insert(0, str(BENCH))

import bench_multicast  # noqa: E402
import bench_under_load  # noqa: E402

GROUP = "239.74.163.2"   # run_multicast.toml's, python-can's IPv4 default
CAIC = bench_multicast.CAIC


def _udp_port():
    return bench_multicast.free_port(socket.SOCK_DGRAM)


def test_a_lockstep_run_on_multicast_completes_with_the_figures_of_the_hub_run(tmp_path):
    """Two real processes (`caic boards`, `caic run --lockstep`, 6 s: tracking is taken over t >= 5 s)
    against the same pair through `caic hub`: the same commands on the same plant, the same SYNCs
    from the bring-up's first (it walks the drives one 402 step a SYNC, CanLink._walk_to_enabled),
    so every figure of metrics.json agrees to the last digit, and the boards served as many SYNCs.
    With canopen's walk (SYNC and RPDOs on threads of the wall clock) the plant advanced as many
    bring-up periods as the machine let it: five hub runs gave tracking 1.574-1.613e-4 m, five
    multicast runs 1.567-1.594e-4 m and their measured tensions one 1.22 N code apart."""
    hub = bench_multicast.pair("hub", "3", tmp_path / "hub", 6.0)
    mc = bench_multicast.pair("multicast", "3", tmp_path / "multicast", 6.0)
    assert mc["metrics"]["link"]["bus"]["interface"] == "udp_multicast"
    assert mc["metrics"]["ended"]["how"] == hub["metrics"]["ended"]["how"] == "completed"
    assert mc["metrics"]["constraint_violations"] == 0 and hub["metrics"]["tracking_error_max_m"] is not None
    a, b = (bench_under_load.figures(x["metrics"]) for x in (hub, mc))
    assert len(a) > 20 and set(a) == set(b)
    assert {k: (v, b[k]) for k, v in a.items() if b[k] != v} == {}
    assert mc["cycles"] == hub["cycles"]   # the boards' own count of SYNCs, the bring-up's among them
    assert set(mc["cpu_us_per_cycle"]) == {"run", "boards"}   # two processes: no hub


def test_a_bus_hears_the_others_frames_and_not_its_own():
    kw = dict(interface="udp_multicast", channel=GROUP, port=_udp_port(), fd=False)
    a, b = open_bus(kw), open_bus(kw)
    try:
        a.send(can.Message(arbitration_id=0x701, data=[5], is_extended_id=False))
        got = b.recv(1.0)
        assert got is not None and got.arbitration_id == 0x701 and list(got.data) == [5]
        import select
        # the kernel loops it back to a's socket too: its socket filter drops it there
        assert select.select([a._multicast._socket], [], [], 0.3)[0] == []
        assert a.recv(0.1) is None
        b.send(can.Message(arbitration_id=0x181, data=[1, 2], is_extended_id=False))
        assert a.recv(1.0).arbitration_id == 0x181 and b.recv(0.3) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_a_group_that_is_no_multicast_address_is_refused_naming_it():
    with pytest.raises(LinkError, match="10.1.2.3 is not reachable on this machine: not a multicast address"):
        open_bus(dict(interface="udp_multicast", channel="10.1.2.3", port=_udp_port()))


def test_boards_on_an_unreachable_group_exit_3_with_one_line(tmp_path):
    text = (RIGS / "run_multicast.toml").read_text()
    rf = tmp_path / "run.toml"
    rf.write_text(text.replace('rig = "caic2dof.toml"', f'rig = "{RIGS / "caic2dof.toml"}"')
                  .replace(f'channel = "{GROUP}"', 'channel = "10.1.2.3"'))
    r = subprocess.run(CAIC + ["boards", "--config", str(rf), "--out", str(tmp_path / "b")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 3
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "multicast group 10.1.2.3 is not reachable" in err[0]


def _loopback_only(args):
    """`args` in a network namespace of its own: lo alone, up (unshare -n: root or user namespaces)."""
    import shlex
    try:
        r = subprocess.run(["unshare", "-n", "sh", "-c", "ip link set lo up && " + shlex.join(args)],
                           capture_output=True, text=True, timeout=60)
    except FileNotFoundError:
        pytest.skip("no unshare here")
    if "unshare:" in r.stderr or "Operation not permitted" in r.stderr:
        pytest.skip(f"no network namespace here: {r.stderr.strip()}")
    return r


EXCHANGE = """
import sys, can
from caic.drivers.can402 import open_bus
kw = dict(interface="udp_multicast", channel=sys.argv[1], port=43113, fd=False)
a, b = open_bus(kw), open_bus(kw)
a.send(can.Message(arbitration_id=0x701, data=[5], is_extended_id=False))
m = b.recv(1.0)
print(a.loopback, m is not None and m.arbitration_id == 0x701, a.recv(0.3) is None)
"""


def test_on_a_machine_with_loopback_alone_an_ipv4_group_stays_on_lo():
    """No route for the group (python-can's stock bus: "No such device" joining it): on lo."""
    r = _loopback_only([sys.executable, "-c", EXCHANGE, GROUP])
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["True", "True", "True"]


def test_on_a_machine_with_loopback_alone_an_ipv6_group_fails_in_one_line_naming_both_errors(tmp_path):
    text = (RIGS / "run_multicast.toml").read_text()
    rf = tmp_path / "run.toml"
    rf.write_text(text.replace('rig = "caic2dof.toml"', f'rig = "{RIGS / "caic2dof.toml"}"')
                  .replace(f'channel = "{GROUP}"', 'channel = "ff15:7079:7468:6f6e:6465:6d6f:6d63:6173"'))
    r = _loopback_only(CAIC + ["boards", "--config", str(rf), "--out", str(tmp_path / "b")])
    assert r.returncode == 3
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "not reachable on this machine" in err[0]
    assert "No such device" in err[0] and "on lo: [Errno 101] Network is unreachable" in err[0]
