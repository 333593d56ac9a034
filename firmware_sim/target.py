"""The emulated target of a processor-in-the-loop run: caic.pil's runner "m4f", registered in the
`caic.targets` entry points (caic.drivers.links.target), so that the controller package names no
emulator. The program (csrc/build/arm/pil.elf, the float build, -O2) runs on qemu-system-arm's
mps2-an386, a Cortex-M4F, its CMSDK UART0 on qemu's stdio, under -icount shift=0 so that the
instructions each cycle takes (SysTick) are deterministic. Only the standard library.
"""
from __future__ import annotations

import ctypes
import pathlib
import shutil
import signal
import subprocess
import sys

from caic import child
from caic.errors import TargetError

QEMU = "qemu-system-arm"


def qemu_command(elf) -> list:
    """The qemu-system-arm command line that runs a pil.elf with its UART0 on stdio: TargetError
    naming the package to install where qemu is not on PATH."""
    qemu = shutil.which(QEMU)
    if qemu is None:
        raise TargetError(f"{QEMU} not found on PATH: install the package qemu-system-arm")
    return [qemu, "-M", "mps2-an386", "-cpu", "cortex-m4", "-icount", "shift=0", "-display", "none",
            "-monitor", "none", "-serial", "stdio", "-semihosting-config", "enable=on,target=native",
            "-kernel", str(elf)]


def _die_with_parent() -> None:
    """In the child before exec (Linux): SIGTERM it when this process dies, so that a host killed
    outright leaves no qemu behind (qemu does not stop when its stdin closes)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class M4F:
    """Runner "m4f": program (a pil.elf) on qemu, checked when made (qemu on PATH); `start(stderr)`
    the process, its stdin and stdout the target's UART; `stop(proc)` it (again: nothing).
    `counted`: each reply carries the instructions its cycle took."""

    counted = True

    def __init__(self, program):
        self.program = pathlib.Path(program)
        self.command = qemu_command(self.program)

    def start(self, stderr) -> subprocess.Popen:
        return subprocess.Popen(self.command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=stderr,
                                start_new_session=True,
                                preexec_fn=_die_with_parent if sys.platform == "linux" else None)

    stop = staticmethod(child.stop)
