"""Which keyword arguments python-can's bus for an interface takes, so that a run file's
[link.bus] table is checked at load (a key python-can would ignore is a typo named there).
Reads python-can's own classes; knows neither the controller nor the plant."""
from __future__ import annotations

from caic import schema
from caic.schema import ConfigFileError

# python-can's keyword arguments that any interface's bus takes: can.Bus's own (interface,
# channel, config_context, ignore_config), BusABC's can_filters, and those python-can's
# configuration handles for every interface (bitrate, data_bitrate, fd, timing, state,
# receive_own_messages; a timing's own keys are added from can.typechecking)
BUS_GENERIC = ("interface", "channel", "config_context", "ignore_config", "can_filters", "bitrate",
               "data_bitrate", "fd", "timing", "state", "receive_own_messages")


def bus_keywords(interface: str) -> set | None:
    """The keyword arguments python-can's bus for `interface` takes: BUS_GENERIC, the bit timing's
    keys, every named parameter of the interface class's __init__ (and its bases'), and the keys its
    code reads from **kwargs (kvaser's, systec's, ...). None when the interface's module cannot be
    imported here (a vendor library missing: opening the bus says so). ValueError for an
    interface python-can does not have."""
    import importlib
    import inspect
    import re

    import can
    import can.typechecking
    from can.interfaces import BACKENDS
    if interface not in BACKENDS:
        raise ValueError(f"python-can has no interface {interface!r} (one of {', '.join(sorted(BACKENDS))})")
    module, name = BACKENDS[interface]
    try:
        cls = getattr(importlib.import_module(module), name)
    except Exception:   # noqa: BLE001 - a vendor module that does not load here
        return None
    known = set(BUS_GENERIC) | set(can.typechecking.BitTimingDict.__annotations__) \
        | set(can.typechecking.BitTimingFdDict.__annotations__)
    read = re.compile(r"""kwargs(?:\.get|\.pop|\.setdefault)?\(\s*["'](\w+)["']|kwargs\[\s*["'](\w+)["']\s*\]"""
                      r"""|["'](\w+)["']\s+(?:not\s+)?in\s+kwargs""")
    for c in cls.__mro__:
        if c is can.BusABC or c is object:
            break
        if "__init__" in vars(c):
            known |= {p.name for p in inspect.signature(c.__init__).parameters.values()
                      if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name != "self"}
        try:
            known |= {g for m in read.finditer(inspect.getsource(c)) for g in m.groups() if g}
        except (OSError, TypeError):
            pass
    return known


def check_bus(bus: dict, src: str) -> None:
    """ConfigFileError naming [link.bus] and the key for a key python-can's interface does not take
    (it would reach the bus unchecked: python-can ignores most of them). No interface given: the
    user's can.conf names it (none: nothing to check, opening the bus says so)."""
    if not bus:
        return
    rate = bus.get("bitrate")
    if rate is not None and (isinstance(rate, bool) or not isinstance(rate, (int, float))
                             or not 10_000 <= rate <= 1_000_000):
        # CAN 2.0's bit rates: 10 kbit/s to 1 Mbit/s (ISO 11898); the bus load is planned on it
        raise ConfigFileError(f"{src}: [link.bus] bitrate: must be a number of bit/s in 10000..1000000 "
                              f"(CAN 2.0), got {rate!r}")
    port = bus.get("port")   # a TCP or UDP port (socketcand, udp_multicast): 16 bits
    if port is not None and (isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535):
        raise ConfigFileError(f"{src}: [link.bus] port: must be an integer in 0..65535 (a TCP/UDP port), got {port!r}")
    interface = bus.get("interface")
    if interface is None:
        import can
        try:
            interface = can.util.load_config(config=dict(bus)).get("interface")
        except Exception:   # noqa: BLE001 - no can.conf: the bus cannot be opened, bring-up says so
            return
    if not isinstance(interface, str):
        raise ConfigFileError(f"{src}: [link.bus] interface: expected a python-can interface name, got {interface!r}")
    try:
        known = bus_keywords(interface)
    except ValueError as exc:
        raise ConfigFileError(f"{src}: [link.bus] interface: {exc}") from None
    if known is None:
        return
    for key in sorted(bus):
        if key not in known:
            raise schema.unknown(src, key, bus[key], known, f"[link.bus] ({interface} interface) ")
