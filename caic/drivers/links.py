"""Links found by name, as python-can finds its interfaces through `can.interface`: the run file's
`[link]` type and profile make a key ("can:caic", "can:epos4", "serial"), and two entry-point
groups map it to what opens that link, so that the controller package names no link class and no
emulator:

- `caic.links`: the host's side, a Link class with `from_run_file(io, cfg, **context)`: on a CAN
  link io is the host's bus and the context period_s and board_gains; on a serial link io is one
  open port and the context n, m_per_count, N_per_code and board_gains. "direct", the plant in
  this process driven as a board would be (firmware_sim.direct.DirectLink, its own arguments: no
  run file names it, `caic sim` opens it), is registered there too.
- `caic.emulations` (registered by firmware_sim): the drives' side, emulated over a plant: on a
  CAN link a class taking (rig, canopen network, node_ids=, own_clock=, hold_until_detached=)
  whose `start()` puts the drives on the network; on a serial link one taking (rig, watchdog_s=,
  sizes=, lockstep=) that serves its boards on pseudo-terminals (`paths`).
- `caic.targets`: what runs the controller's program in the loop (caic.pil's runners): a class
  taking the program's path, checked when made (TargetError naming what to install), with
  `start(stderr)` -> the process (its stdin and stdout the target's link), `stop(proc)` and
  `counted` (the replies carry instructions per cycle). "host", the host's build, is caic's;
  "m4f", the emulated Cortex-M4F, firmware_sim's.

Each name is loaded on first use, so a run against real drives loads no emulator. Only the
standard library.
"""
from __future__ import annotations

import functools
from importlib import metadata

LINKS, EMULATIONS, TARGETS = "caic.links", "caic.emulations", "caic.targets"


def key(cfg) -> str:
    """The factory's key of a run file's [link]: its type, and its profile where the type has one."""
    profile = getattr(cfg, "profile", None)
    return cfg.type if profile is None else f"{cfg.type}:{profile}"


def registered(group: str) -> list:
    """The names registered in an entry-point group, sorted."""
    return sorted({ep.name for ep in metadata.entry_points(group=group)})


@functools.cache
def _load(group: str, name: str):
    for ep in metadata.entry_points(group=group):
        if ep.name == name:
            return ep.load()
    known = registered(group)
    raise LookupError(f"no {'target' if group == TARGETS else 'link'} is registered as {name!r} in the "
                      f"{group!r} entry points (registered: {', '.join(known) if known else 'none'})"
                      + (f"; the emulated {'target is' if group == TARGETS else 'drives are'} firmware_sim's: "
                         f"is it installed (pip install -e .)?" if group in (EMULATIONS, TARGETS) else ""))


def host_link(name: str):
    """The host's link class registered as name ("can:caic", ...): LookupError naming name and
    what is registered when none is."""
    return _load(LINKS, name)


def emulation(name: str):
    """The emulated drives registered as name: LookupError naming name and what is registered
    (none: firmware_sim is not installed) when none is."""
    return _load(EMULATIONS, name)


def target(name: str):
    """The runner registered as name ("host", "m4f"): LookupError naming name and what is
    registered when none is."""
    return _load(TARGETS, name)
