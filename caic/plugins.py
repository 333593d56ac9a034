"""The emulated plant and boards, found by name: the controller package never imports firmware_sim.

firmware_sim registers its modules under the `caic.plant` entry-point group (pyproject.toml), as
python-can's interfaces come in through `can.interface`: `plant("rig")` is the module registered
as "rig", loaded on first use (the emulated drives of a link come through caic.drivers.links). A run against real drives asks for none of them, so neither
firmware_sim nor MuJoCo is loaded; an installation without them says which name is missing.
Only the standard library.
"""
from __future__ import annotations

import functools
from importlib import metadata

GROUP = "caic.plant"


@functools.cache
def plant(name: str):
    """The module registered as `name` in the caic.plant entry points (LookupError naming it when
    none is: firmware_sim is not installed)."""
    for ep in metadata.entry_points(group=GROUP):
        if ep.name == name:
            return ep.load()
    raise LookupError(f"nothing is registered as {name!r} in the {GROUP!r} entry points: the emulated plant "
                      f"and boards (firmware_sim) are not installed here (pip install -e .)")
