"""A child process the run started (the target's emulator, a host build of the target's program),
stopped: terminated, killed if it has not ended 5 s later, its pipes closed. Standard library
only: firmware_sim's emulator (firmware_sim.target) and caic.pil's host runner share it."""
from __future__ import annotations

import subprocess


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()   # its stdin closing does not stop qemu
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    for f in (proc.stdin, proc.stdout):
        if f is not None:
            f.close()
