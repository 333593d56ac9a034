"""Processor in the loop (caic.pil, csrc/pil, csrc/arm/pil_main.c): the config's wire fields are every
leaf of caic_ctl_cfg; the host's float build behind the protocol is caic.ctl.Controller within
float's precision; the emulated Cortex-M4F, replaying a closed-loop run's inputs, gives the host
float build's outputs bit for bit once both take sinf and cosf from the same place, and within a
stated bound with their own libm; qemu's absence is named; the process is stopped."""
from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest

from caic._native import ffi
from caic.ctl import Controller
from caic.errors import ConfigError
from caic.pil import (PROGRAMS, ROOT, TRIG_PROGRAMS, TargetController, TargetError, agreement, first_difference,
                      require, ulps)
from caic.protocol import pil as proto

sys.path.insert(0, str(ROOT / "bench"))
import bench_pil  # noqa: E402

HAVE_CROSS = shutil.which("arm-none-eabi-gcc") is not None
needs_qemu = pytest.mark.skipif(shutil.which("qemu-system-arm") is None,
                                reason="qemu-system-arm is not installed (make tools installs it)")


@pytest.fixture(scope="module")
def built():
    """make -C csrc pil: the target's ELFs where the cross compiler is there, the host programs."""
    targets = ["pil"] if HAVE_CROSS else [str(p.relative_to(ROOT / "csrc"))
                                         for p in (PROGRAMS["host"], TRIG_PROGRAMS["host"])]
    subprocess.run(["make", "-C", str(ROOT / "csrc"), *targets], check=True, stdout=subprocess.DEVNULL)


@pytest.fixture(scope="module")
def recorded():
    """A closed-loop run of caic.ctl.Controller on bench_pil's plant, 3 cables, 500 cycles (5 s)."""
    inputs, steps, theta = bench_pil.record(1, 500)
    return inputs, steps


def test_the_wire_carries_every_leaf_of_caic_ctl_cfg_in_the_c_tables_order(built):
    """The C table (pil_host --fields, compiled against the real header) and the walk of the cffi
    declaration name the same leaves, kinds and counts in the same order, and the C table's leaves
    tile the struct: between one and the next only alignment padding (less than a double)."""
    lines = subprocess.run([str(PROGRAMS["host"]), "--fields"], check=True, capture_output=True,
                           text=True).stdout.splitlines()
    size = int(lines[-1].split()[1])
    table = [line.split() for line in lines[:-1]]
    assert [(name, kind, int(n)) for name, kind, n, *_ in table] == list(proto.cfg_fields(ffi))
    spans = sorted((int(off) + k * int(stride), int(off) + k * int(stride) + int(el))
                   for _, _, n, off, stride, el in table for k in range(int(n)))
    assert spans[0][0] == 0
    gaps = [b[0] - a[1] for a, b in zip(spans, spans[1:])] + [size - spans[-1][1]]
    assert min(gaps) >= 0 and max(gaps) < 8   # overlapping leaves, or a field the table misses


def test_the_host_float_build_behind_the_protocol_is_the_controller_in_float(built, recorded):
    """Every config field crosses the wire: the float build's run of the recorded inputs has the
    double Controller's phases, supervisor states and flags, and its commands and estimates within
    float's precision of the double's."""
    inputs, steps = recorded
    with TargetController(runner="host", **bench_pil.fields(1)) as ctl:
        run = bench_pil.replay(ctl, inputs)
        assert ctl.target["instructions_per_cycle_max"] is None
    a = agreement(steps, run)
    assert a["phase_mismatches"] == a["sup_state_mismatches"] == a["unit_mismatches"] == 0
    assert a["cycle_mismatches"] == a["cause_mismatches"] == 0
    assert a["cmd"]["abs"] < 1e-3 and a["ld"]["abs"] < 1e-6 and a["l"]["abs"] < 1e-7
    assert a["w"]["ulps"] is None   # the double run is not float32: no ulps claimed
    assert a["sp"]["abs"] < 0.05 and a["theta"]["abs"] < 1e-4


@needs_qemu
@pytest.mark.skipif(not HAVE_CROSS, reason="arm-none-eabi-gcc is not installed (make tools installs it)")
def test_the_m4f_replays_a_closed_loop_run_as_the_host_float_build_does_but_for_libm_trig(built, recorded):
    """500 cycles (5 s) of a closed-loop run's inputs, 3 cables, on the emulated Cortex-M4F and the
    host's float build. With sinf and cosf through double on both (TRIG_PROGRAMS) every output agrees
    bit for bit: no fused multiply-add, no other precision anywhere. With each end's own libm
    (newlib's fdlibm sinf/cosf on the target, glibc's on the host) the first difference is in a
    cycle past calibration, every discrete output and the inputs' own conversions (l, T) stay
    identical, and the reals stay within 1024 ulps of their field's largest magnitude."""
    inputs, _ = recorded
    runs, figures = {}, {}
    for name, runner, program in (("host", "host", None), ("m4f", "m4f", None),
                                  ("host_trig", "host", TRIG_PROGRAMS["host"]),
                                  ("m4f_trig", "m4f", TRIG_PROGRAMS["m4f"])):
        with TargetController(runner=runner, program=program, **bench_pil.fields(1)) as ctl:
            runs[name] = bench_pil.replay(ctl, inputs)
            figures[name] = ctl.target
    assert first_difference(runs["host_trig"], runs["m4f_trig"]) is None
    a = agreement(runs["host"], runs["m4f"])
    first = first_difference(runs["host"], runs["m4f"])
    assert first is None or runs["host"][first[0]].phase == "track"
    assert all(v == 0 for k, v in a.items() if k.endswith("_mismatches"))
    assert a["l"]["ulps"] == a["T"]["ulps"] == a["t_s"]["ulps"] == 0
    assert max(a[f]["range_ulps"] for f in ("cmd", "theta_d", "ld", "sp", "u", "w", "theta", "fit_r",
                                            "statics_r")) <= 1024
    t = figures["m4f"]
    assert t["cycles"] == 500 and 1000 < t["instructions_per_cycle_p99"] <= t["instructions_per_cycle_max"]
    assert 0 < t["stack_bytes_max"] < 16384 and not t["stack_overflowed_paint"]


@pytest.mark.skipif(not HAVE_CROSS, reason="arm-none-eabi-gcc is not installed (make tools installs it)")
def test_the_controller_code_on_the_target_has_no_fused_multiply_add(built):
    """-std=c99 (and -ffp-contract=off, stated) keeps a * b + c two roundings in the controller: the
    ELF's VFMA/VFMS/VFNMA/VFNMS are all inside newlib's libm (its trig kernels, and expm1f and
    acosf, which the statics check's capstan band calls), none in a function of the project's
    own objects."""
    dump = subprocess.run(["arm-none-eabi-objdump", "-d", str(PROGRAMS["m4f"])], check=True,
                          capture_output=True, text=True).stdout
    fused, fn = set(), None
    for line in dump.splitlines():
        if line.endswith(">:"):
            fn = line.split("<")[1][:-2]
        elif "\tvf" in line and any(f"\t{op}" in line for op in ("vfma", "vfms", "vfnma", "vfnms")):
            fused.add(fn)
    ours = set()
    for obj in (ROOT / "csrc" / "build" / "arm").glob("*.o"):
        syms = subprocess.run(["arm-none-eabi-nm", "--defined-only", str(obj)], check=True,
                              capture_output=True, text=True).stdout
        ours |= {line.split()[-1] for line in syms.splitlines() if line.split()[1:2] and line.split()[1] in "tT"}
    assert ours and fused and not (fused & ours), sorted(fused & ours)
    assert all(f.startswith(("__kernel_", "__ieee754_")) or f in ("expm1f", "sinf", "cosf") for f in fused)


def test_a_missing_qemu_is_named_with_its_package(built, monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    if not PROGRAMS["m4f"].exists():
        pytest.skip("no target ELF (arm-none-eabi-gcc is not installed)")
    with pytest.raises(TargetError, match="install the package qemu-system-arm"):
        TargetController(runner="m4f", **bench_pil.fields(1))


def test_the_process_is_stopped_on_close_and_on_an_error_in_the_block(built):
    with pytest.raises(KeyboardInterrupt):
        with TargetController(runner="host", **bench_pil.fields(1)) as ctl:
            proc = ctl._proc
            ctl.step(np.zeros(3, dtype=np.int32), np.full(3, 20.0))
            raise KeyboardInterrupt   # what Ctrl-C raises in the with block
    assert proc.poll() is not None
    ctl = TargetController(runner="host", **bench_pil.fields(1))
    ctl.close()
    assert ctl._proc.poll() is not None
    ctl.close()   # again: nothing


def test_a_bad_config_is_named_before_anything_is_started(built):
    f = bench_pil.fields(1)
    f["coord"]["aic"]["Kbar"] = -1.0
    with pytest.raises(ConfigError):
        TargetController(runner="host", **f)
    with pytest.raises(ConfigError):
        Controller(**f)


def test_ulps_count_the_floats_between_two_values():
    one = np.float32(1.0)
    assert ulps([1.0], [float(np.nextafter(one, np.float32(2)))])[0] == 1
    assert ulps([0.0], [-0.0])[0] == 0
    tiny = float(np.nextafter(np.float32(0), np.float32(1)))
    assert ulps([tiny], [-tiny])[0] == 2


@needs_qemu
@pytest.mark.skipif(not HAVE_CROSS, reason="arm-none-eabi-gcc is not installed (make tools installs it)")
def test_a_host_killed_outright_leaves_no_qemu_behind(built):
    """qemu does not stop when its stdin closes; the child is SIGTERMed when its parent dies."""
    import os
    import signal
    import time
    code = ("import os, signal, sys; sys.path.insert(0, 'bench'); import bench_pil; "
            "from caic.pil import TargetController; "
            "c = TargetController(runner='m4f', **bench_pil.fields(1)); "
            "print(c._proc.pid, flush=True); os.kill(os.getpid(), signal.SIGKILL)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    pid = int(out.stdout.split()[0])
    for _ in range(100):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(pid, signal.SIGKILL)
        pytest.fail("qemu outlived its parent")


def test_the_target_end_refuses_what_the_protocol_has_not_and_moves_nothing(built):
    """Through the host program: an input before any config, a bad CRC and a config of the wrong
    length are each answered by ERR with its reason; a good config is then still accepted."""
    from caic._native import lib
    from caic.ctl import _fill
    cfg = ffi.new("caic_ctl_cfg *")
    _fill(cfg, bench_pil.fields(1), "")
    good = proto.encode_cfg(ffi, cfg)
    bad_crc = bytearray(good)
    bad_crc[3] ^= 0x01 if bad_crc[3] not in (0x00, 0x01) else 0x02
    short = proto.frame(bytes([proto.CFG]) + b"\x01" * 10)
    zero = np.zeros(3)
    before = proto.encode_in(np.zeros(3, dtype=np.int32), zero, np.zeros(3, dtype=np.int32), None, None,
                             np.zeros(2), np.zeros(2))
    replies = subprocess.run([str(PROGRAMS["host"])], input=before + bytes(bad_crc) + short + good,
                             capture_output=True, check=True).stdout
    got = proto.Receiver().feed(replies)
    assert [p[:2] for p in got[:3]] == [bytes([proto.ERR, 4]), bytes([proto.ERR, 1]), bytes([proto.ERR, 3])]
    assert proto.decode_cfg_ack(got[3]) == (lib.CAIC_OK, 3, 2)
    with pytest.raises(ValueError, match="before a config"):
        proto.decode_out(got[0], 3, 2)


def test_a_non_finite_tension_is_named_and_the_target_keeps_stepping(built):
    from caic.errors import NonFiniteError
    with TargetController(runner="host", **bench_pil.fields(1)) as ctl:
        ctl.step(np.zeros(3, dtype=np.int32), np.full(3, 20.0))
        with pytest.raises(NonFiniteError, match=r"tension_N\[1\]"):
            ctl.step(np.zeros(3, dtype=np.int32), [20.0, np.nan, 20.0])
        s = ctl.step(np.zeros(3, dtype=np.int32), np.full(3, 20.0))
        assert s.cycle == 1 and s.phase == "pretension"


def test_a_program_not_built_is_named_with_the_make_that_builds_it(tmp_path):
    for runner in ("m4f", "host"):
        with pytest.raises(TargetError, match=r"pil\.elf not found: build it with make -C csrc pil"):
            require(runner, tmp_path / "pil.elf")
