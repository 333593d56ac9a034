"""The whole controller on a target, in the loop: `TargetController` takes caic.ctl.Controller's
config fields and gives its `step()` -> caic.ctl.Step, but the step runs at the far end of a serial
link (the protocol of csrc/pil/caic_pil.h, caic.protocol.pil), in the code a target is flashed with:

- runner "m4f": csrc/build/arm/pil.elf on an emulated Cortex-M4F (qemu; firmware_sim.target) whose
  replies carry the instructions each cycle took; the stack each step wrote is measured by painting;
- runner "host": csrc/build/float/pil_host, the host's float build of the same C, the reference the
  target's outputs are compared with (`agreement`).

Both are built by `make -C csrc pil`; what runs each is found by name in the `caic.targets` entry
points (caic.drivers.links.target), so that this package names no emulator. The process is
stopped on close(), at the end of a with block (an exception or Ctrl-C included) and when the
object is collected. `target` holds the figures of the cycles run: instructions per cycle (max,
p99) and the stack's high-water mark.
"""
from __future__ import annotations

import os
import pathlib
import select
import subprocess
import tempfile
import weakref

import numpy as np

from caic import child
from caic._native import check, ffi, lib
from caic.ctl import CAUSES, PHASES, UNITS, Step, _fill, sup_record
from caic.drivers import links
from caic.errors import ConfigError, TargetError
from caic.kin import CABLES_PER_SEGMENT, JOINTS_PER_SEGMENT
from caic.protocol import pil as proto
from caic.sup import STATES

ROOT = pathlib.Path(__file__).resolve().parent.parent
PROGRAMS = {"m4f": ROOT / "csrc" / "build" / "arm" / "pil.elf",
            "host": ROOT / "csrc" / "build" / "float" / "pil_host"}
# the same with sinf and cosf through the double functions, rounded once (csrc/pil/pil_trig.c): the
# builds that show which part of the two ends' disagreement is their libm's float trig
TRIG_PROGRAMS = {"m4f": ROOT / "csrc" / "build" / "arm" / "pil_trig.elf",
                 "host": ROOT / "csrc" / "build" / "float" / "pil_host_trig"}
PAINT_BYTES = 16384   # csrc/arm/pil_main.c's painted region: a figure this large means it overflowed


def find_runner(name: str, program=None):
    """The runner registered as name in caic.targets, made for program (default: PROGRAMS[name]) and
    so checked before anything starts: TargetError naming what to build (make -C csrc pil) or
    install (qemu-system-arm) where it is missing."""
    if name not in PROGRAMS:
        raise ValueError(f"runner: one of {', '.join(PROGRAMS)}, got {name!r}")
    path = pathlib.Path(program) if program is not None else PROGRAMS[name]
    if not path.exists():
        raise TargetError(f"{path} not found: build it with make -C csrc pil")
    try:
        return links.target(name)(path)
    except LookupError as exc:
        raise TargetError(str(exc)) from None


def require(name: str, program=None) -> pathlib.Path:
    """The program a runner needs, checked before anything starts (see find_runner)."""
    return find_runner(name, program).program


class Host:
    """Runner "host": program (pil_host) as a child process, its stdin and stdout the link; it ends
    when its stdin closes, as when this process dies. Its replies count no instructions."""

    counted = False

    def __init__(self, program):
        self.program = pathlib.Path(program)

    def start(self, stderr) -> subprocess.Popen:
        return subprocess.Popen([str(self.program)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=stderr, start_new_session=True)

    stop = staticmethod(child.stop)


class TargetController:
    """caic_ctl on a target (see the module doc): the fields of caic.ctl.Controller; runner "m4f"
    or "host"; program: the ELF or executable (default: PROGRAMS[runner]); timeout_s: the longest
    wait for one reply. The target keeps no black box (blackbox_rows 0)."""

    def __init__(self, blackbox_rows: int = 0, *, runner: str = "m4f", program=None,
                 timeout_s: float = 60.0, **fields):
        self._runner = find_runner(runner, program)
        if blackbox_rows:
            raise ConfigError("blackbox_rows: the target keeps no black box (0)")
        self._cfg = ffi.new("caic_ctl_cfg *")
        _fill(self._cfg, fields, "")
        check(lib.caic_ctl_check(self._cfg))   # the bad field named before anything is started
        self.m, self.n_joints = CABLES_PER_SEGMENT * int(self._cfg.n_seg), JOINTS_PER_SEGMENT * int(self._cfg.n_seg)
        self.runner, self.timeout_s = runner, float(timeout_s)
        self._err = tempfile.TemporaryFile()
        self._proc = self._runner.start(self._err)
        self._finalizer = weakref.finalize(self, self._runner.stop, self._proc)
        self._rx = proto.Receiver()
        self._pending: list = []
        self.instructions: list = []
        self.stack_bytes: list = []
        self._counts = np.zeros(self.m, dtype=np.int32)
        self._codes = np.zeros(self.m, dtype=np.int32)
        self._T = np.zeros(self.m)
        self._th = np.zeros(self.n_joints)
        self._thd = np.zeros(self.n_joints)
        try:
            ack = proto.decode_cfg_ack(self._exchange(proto.encode_cfg(ffi, self._cfg)))
            check(ack.status)
            if (ack.m, ack.n_joints) != (self.m, self.n_joints):
                raise TargetError(f"the target took {ack.m} cables, {ack.n_joints} joints; sent {self.m}, "
                                  f"{self.n_joints}")
        except BaseException:
            self.close()
            raise

    # --- the link ---------------------------------------------------------------------------
    def _exchange(self, wire: bytes) -> bytes:
        try:
            self._proc.stdin.write(wire)
            self._proc.stdin.flush()
        except (BrokenPipeError, OSError) as exc:
            raise self._died("could not be written to") from exc
        fd = self._proc.stdout.fileno()
        while not self._pending:
            ready, _, _ = select.select([fd], [], [], self.timeout_s)
            if not ready:
                raise TargetError(f"{self.runner}: no reply within {self.timeout_s:g} s")
            data = os.read(fd, 65536)
            if not data:
                raise self._died("closed its output")
            try:
                self._pending += self._rx.feed(data)
            except ValueError as exc:
                raise TargetError(f"{self.runner}: {exc}") from exc
        return self._pending.pop(0)

    def _died(self, what: str) -> TargetError:
        self._err.seek(0)
        tail = self._err.read()[-400:].decode(errors="replace").strip().replace("\n", " | ")
        rc = self._proc.poll()
        return TargetError(f"{self.runner} {what}" + (f" (exit {rc})" if rc is not None else "")
                           + (f": {tail}" if tail else ""))

    def close(self) -> None:
        """Stop the target's process (again: nothing)."""
        self._finalizer()
        self._err.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- the controller ---------------------------------------------------------------------
    def step(self, counts, tension_N=None, codes=None, drive_ok=None, seq=None,
             theta_d=None, theta_d_dot=None) -> Step:
        """One cycle, as caic.ctl.Controller.step (the same arguments, the same Step)."""
        self._counts[...] = counts
        if tension_N is not None:
            self._T[...] = tension_N
        if codes is not None:
            self._codes[...] = codes
        if theta_d is not None:
            self._th[...] = theta_d
        if theta_d_dot is not None:
            self._thd[...] = theta_d_dot
        wire = proto.encode_in(self._counts, self._T, self._codes, drive_ok, seq, self._th, self._thd)
        try:
            o = proto.decode_out(self._exchange(wire), self.m, self.n_joints)
        except ValueError as exc:
            raise TargetError(f"{self.runner}: {exc}") from exc
        check(o.status, {"tension_N": self._T, "theta_d": self._th, "theta_d_dot": self._thd})
        self.instructions.append(o.instructions)
        self.stack_bytes.append(o.stack_bytes)
        r, m = o.reals, self.m
        sup_cause, first, fault, latched = sup_record(o.sup.__getitem__)
        return Step(r["cmd"], UNITS[o.unit], PHASES[o.phase], CAUSES[o.cause], int(o.cause_index),
                    STATES[o.sup["state"]], sup_cause, int(o.cycle), float(o.t_s), r["theta_d"], r["ld_m"],
                    r["l_m"], r["T_N"], r["sp_N"], r["u_N"], r["T_ff_N"], r["w"].reshape(m, 4), r["theta"],
                    r["fit_r"], o.flags, r["statics_r"] if o.has_statics_r else None, first, fault, latched)

    @property
    def target(self) -> dict:
        """The cycles' figures on the target: instructions per cycle (max, p99; None where not
        counted, the host runner) and the stack's high-water mark [bytes]."""
        counted = self._runner.counted and bool(self.instructions)
        ins = np.asarray(self.instructions, dtype=float)
        return {"runner": self.runner, "cycles": len(self.instructions),
                "instructions_per_cycle_max": int(ins.max()) if counted else None,
                "instructions_per_cycle_p99": float(np.percentile(ins, 99)) if counted else None,
                "stack_bytes_max": int(max(self.stack_bytes)) if counted else None,
                "stack_overflowed_paint": counted and max(self.stack_bytes) >= PAINT_BYTES}


# --- agreement of two runs of the same inputs ---------------------------------------------------
def _ordered(x: np.ndarray) -> np.ndarray:
    """float32 values as integers in the order of the reals (adjacent floats differ by 1)."""
    i = np.asarray(x, dtype=np.float32).view(np.int32).astype(np.int64)
    return np.where(i < 0, -(i & 0x7FFFFFFF), i)


def ulps(a, b) -> np.ndarray:
    """Units in the last place of float32 between a and b (float32 values, as float64 or float32):
    0 where they are the same number (+0 and -0 included)."""
    return np.abs(_ordered(a) - _ordered(b))


REAL_FIELDS = ("cmd", "t_s", "theta_d", "ld", "l", "T", "sp", "u", "T_ff", "w", "theta", "fit_r", "statics_r")
EXACT_FIELDS = ("unit", "phase", "cause", "cause_index", "sup_state", "sup_cause", "cycle", "flags")


def agreement(a: list, b: list) -> dict:
    """Two runs' Steps cycle by cycle: for the reals {field: {"ulps": the largest difference in
    float32 ulps of the values compared (None where a run's values are not all float32, a double
    build's: a value near 0 that is a difference of large ones makes this large), "range_ulps": the
    largest absolute difference in float32 ulps of the field's largest magnitude in the run, "abs":
    the largest absolute difference}} (statics_r where both gave one), and for what must be equal
    {field_mismatches: cycles where they differ} (statics_r_mismatches: cycles where one run gave a
    statics residual and the other none)."""
    if len(a) != len(b):
        raise ValueError(f"runs of {len(a)} and {len(b)} cycles")
    out = {f: {"ulps": 0, "range_ulps": 0.0, "abs": 0.0} for f in REAL_FIELDS}
    scale = dict.fromkeys(REAL_FIELDS, 0.0)
    out.update({f"{f}_mismatches": 0 for f in EXACT_FIELDS})
    out["statics_r_mismatches"] = 0
    for sa, sb in zip(a, b):
        for f in REAL_FIELDS:
            x, y = getattr(sa, f), getattr(sb, f)
            if x is None or y is None:
                out["statics_r_mismatches"] += (x is None) != (y is None)
                continue
            x, y = np.ravel(x).astype(float), np.ravel(y).astype(float)
            if not x.size:
                continue
            r = out[f]
            r["abs"] = max(r["abs"], float(np.abs(x - y).max()))
            scale[f] = max(scale[f], float(np.abs(x).max()), float(np.abs(y).max()))
            single = np.array_equal(x.astype(np.float32), x) and np.array_equal(y.astype(np.float32), y)
            if r["ulps"] is not None:
                r["ulps"] = max(r["ulps"], int(ulps(x, y).max())) if single else None
        for f in EXACT_FIELDS:
            out[f"{f}_mismatches"] += not np.array_equal(getattr(sa, f), getattr(sb, f))
    for f in REAL_FIELDS:
        if scale[f] > 0.0:
            out[f]["range_ulps"] = out[f]["abs"] / float(np.spacing(np.float32(scale[f])))
    return out


def first_difference(a: list, b: list):
    """(cycle, the fields that differ there) of the first cycle in which two runs' outputs differ
    at all, or None."""
    for k, (sa, sb) in enumerate(zip(a, b)):
        differ = [f for f in REAL_FIELDS + EXACT_FIELDS
                  if (getattr(sa, f) is None) != (getattr(sb, f) is None)
                  or (getattr(sa, f) is not None and not np.array_equal(getattr(sa, f), getattr(sb, f)))]
        if differ:
            return k, differ
    return None
