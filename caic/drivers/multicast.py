"""python-can's own `udp_multicast` interface as caic opens it: a bus across processes with no
third process (no `caic hub`). Source: python-can 4.x, can/interfaces/udp_multicast/bus.py
(UdpMulticastBus: channel = a multicast group address, IPv4 in 224.0.0.0/4 or IPv6 in ff00::/8,
default group ff15:7079:7468:6f6e:6465:6d6f:6d63:6173 or 239.74.163.2, port 43113, frames packed
with msgpack, the `multicast` extra of python-can).

Two things differ from the stock bus:

- Its own frames. Every member binds the group's port and the kernel loops each datagram back to
  every local member (IP_MULTICAST_LOOP, on by default), the sender's own socket included; the
  stock bus hands them up ("receive_own_messages ... currently unsupported"), so `caic boards`
  would hear its own heartbeats as a second device with its ids. Here frames go out of a socket
  of their own (connected to the group: its source address and port are known) and the receiving
  socket drops datagrams from that address, as python-can's other buses do with
  receive_own_messages = False: in the kernel (a BPF socket filter, drop_own), so that they take
  no room in its buffer and no time, and again in Python.
- A group the machine cannot reach. The stock bus joins the group on the interface the routing
  table picks for it; on a machine with loopback alone there is none ("[Errno 19] No such
  device"), and the stock bus logs that at INFO level only and raises "could not connect to a
  multicast IP network". Here a datagram is first sent to the group on a port of its own (no other
  member hears it) and must come back within PROBE_S; failing that, the same on lo (membership and
  IP_MULTICAST_IF 127.0.0.1, or lo's index for IPv6), and the bus then stays on lo: IPv4 works
  there, IPv6 has no multicast route on lo ("[Errno 101] Network is unreachable"). Neither:
  can.CanInitializationError (LinkError from open_bus) names the group and both errors.
"""
from __future__ import annotations

import functools
import select
import socket
import struct

import can

PROBE_S = 1.0   # how long the probe datagram may take to come back
# the receiving socket's buffer [bytes] (the kernel caps it at net.core.rmem_max): the default
# (212992 here) holds ~170 looped-back datagrams, under three of the snake's cycles (~64 each)
RCVBUF = 4 << 20


def probe(group: str, hop_limit: int = 1, loopback: bool = False) -> str | None:
    """Why multicast to `group` does not reach this machine's own sockets, or None when it does:
    on the interface the routing table picks for the group, or with `loopback` on lo."""
    import ipaddress
    try:
        if not ipaddress.ip_address(group).is_multicast:
            return "not a multicast address (IPv4 224.0.0.0/4, IPv6 ff00::/8)"
    except ValueError:
        return "not an IP address"
    family = socket.AF_INET6 if ":" in group else socket.AF_INET
    rx = socket.socket(family, socket.SOCK_DGRAM)
    tx = socket.socket(family, socket.SOCK_DGRAM)
    try:
        rx.bind(("", 0))
        port = rx.getsockname()[1]
        join(rx, group, loopback)
        on_interface(tx, hop_limit, loopback)
        tx.sendto(b"caic multicast probe", (group, port))
        if not select.select([rx], [], [], PROBE_S)[0]:
            return f"a datagram sent to the group did not come back within {PROBE_S:g} s (IP_MULTICAST_LOOP off?)"
        return None
    except OSError as exc:
        return str(exc)
    finally:
        rx.close()
        tx.close()


def join(sock: socket.socket, group: str, loopback: bool) -> None:
    """`sock` joins `group` on the routing table's interface for it, or on lo."""
    packed = socket.inet_pton(sock.family, group)
    if sock.family == socket.AF_INET:
        where = socket.inet_aton("127.0.0.1") if loopback else struct.pack("@I", socket.INADDR_ANY)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, packed + where)
    else:
        sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_JOIN_GROUP,
                        packed + struct.pack("@I", socket.if_nametoindex("lo") if loopback else 0))


def on_interface(sock: socket.socket, hop_limit: int, loopback: bool) -> None:
    """What `sock` sends to a group goes out with `hop_limit`, and with `loopback` on lo."""
    hops = struct.pack("@I", hop_limit)
    if sock.family == socket.AF_INET:
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, hops)
        if loopback:
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
    else:
        sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, hops)
        if loopback:
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_IF, socket.if_nametoindex("lo"))


SO_ATTACH_FILTER = 26   # linux/asm-generic/socket.h
SKF_NET_OFF = -0x100000   # linux/filter.h: offsets from the IP header


def drop_own(sock: socket.socket, own: tuple):
    """A classic BPF socket filter (socket(7) SO_ATTACH_FILTER, filter.h) on `sock` that drops
    datagrams from `own` (address, port) in the kernel, before they take a place in the receive
    buffer and a system call and an unpack in Python: UDP source port at offset 0 of what the
    filter sees, the IPv4 source address 12 bytes into the IP header (IPv6: the port alone). The
    filter's buffer, to keep; None where the kernel has no such filter (the check in Python stays)."""
    import ctypes
    address, port = own[0], own[1]
    if sock.family == socket.AF_INET:
        prog = [(0x28, 0, 0, 0),                     # ldh [0]: UDP source port
                (0x15, 0, 3, port),                  # jeq port, else accept
                (0x20, 0, 0, SKF_NET_OFF + 12),      # ld [net + 12]: IPv4 source address
                (0x15, 0, 1, struct.unpack("!I", socket.inet_aton(address))[0]),
                (0x06, 0, 0, 0),                     # ret 0: drop
                (0x06, 0, 0, 0xFFFFFFFF)]            # ret all: accept
    else:
        prog = [(0x28, 0, 0, 0), (0x15, 0, 1, port), (0x06, 0, 0, 0), (0x06, 0, 0, 0xFFFFFFFF)]
    buf = ctypes.create_string_buffer(b"".join(struct.pack("HBBI", c, jt, jf, k & 0xFFFFFFFF)
                                                for c, jt, jf, k in prog))
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, struct.pack("HL", len(prog), ctypes.addressof(buf)))
    except (OSError, AttributeError):
        return None
    return buf


@functools.cache
def _loopback_class():
    """python-can's multicast socket set-up (GeneralPurposeUdpMulticastBus._create_socket), joining
    the group on lo; a class made on first use (python-can's interface imported only then)."""
    from can.interfaces.udp_multicast.bus import SO_TIMESTAMPNS, GeneralPurposeUdpMulticastBus

    class Loopback(GeneralPurposeUdpMulticastBus):
        """python-can's socket set-up (GeneralPurposeUdpMulticastBus._create_socket), joining on lo."""

        def _create_socket(self, address_family):
            sock = socket.socket(address_family, socket.SOCK_DGRAM)
            try:
                on_interface(sock, self.hop_limit, True)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
                try:
                    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                    self.timestamp_nanosecond = True
                except OSError:
                    self.timestamp_nanosecond = False
                sock.bind(("", self.port))
                join(sock, self.group, True)
                return sock
            except OSError as exc:
                sock.close()
                raise can.CanInitializationError("could not create or configure socket") from exc

    return Loopback


@functools.cache
def _multicast_class():
    """python-can's UdpMulticastBus sending from a socket of its own and dropping what comes back
    from it (on lo, with loopback True); a class made on first use."""
    from can.interfaces.udp_multicast import UdpMulticastBus

    class Multicast(UdpMulticastBus):
        def __init__(self, loopback: bool = False, **kw):
            if loopback:
                self._on_loopback(**kw)
            else:
                super().__init__(**kw)
            m = self._multicast
            self._tx = socket.socket(socket.AF_INET if m.ip_version == 4 else socket.AF_INET6, socket.SOCK_DGRAM)
            try:
                on_interface(self._tx, m.hop_limit, loopback)
                self._tx.connect((m.group, m.port))
            except OSError:
                self._tx.close()
                super().shutdown()
                raise
            self._own = self._tx.getsockname()[:2]   # the source address of what this bus sends
            self.loopback = loopback
            self._filter = drop_own(m._socket, self._own)   # in the kernel; _recv_internal checks again
            try:   # every member's frames wait here while it is held up
                m._socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
            except OSError:   # the kernel's default then
                pass

        def _on_loopback(self, channel=UdpMulticastBus.DEFAULT_GROUP_IPv6, port=43113, hop_limit=1,
                         receive_own_messages=False, fd=True, **kwargs):
            """UdpMulticastBus.__init__, its socket on lo."""
            if receive_own_messages:
                raise can.CanInterfaceNotImplementedError("receiving own messages is not yet implemented")
            can.BusABC.__init__(self, channel, **kwargs)
            self._multicast = _loopback_class()(channel, port, hop_limit)
            self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20

        def _recv_internal(self, timeout):
            from can.interfaces.udp_multicast.utils import unpack_message
            result = self._multicast.recv(timeout)
            if not result:
                return None, False
            data, sender, stamp = result
            if tuple(sender[:2]) == self._own:   # looped back to this bus's own receiving socket
                return None, False
            try:
                msg = unpack_message(data, replace={"timestamp": stamp}, check=True)
            except Exception as exc:   # noqa: BLE001 - as the stock bus: not a frame
                raise can.CanOperationError("could not unpack received message") from exc
            if self.protocol is not can.CanProtocol.CAN_FD and msg.is_fd:
                return None, False
            return msg, False

        def send(self, msg: can.Message, timeout: float | None = None) -> None:
            from can.interfaces.udp_multicast.utils import pack_message
            if self.protocol is not can.CanProtocol.CAN_FD and msg.is_fd:
                raise can.CanOperationError("cannot send FD message over bus with CAN FD disabled")
            self._tx.settimeout(timeout)
            try:
                self._tx.send(pack_message(msg))
            except TimeoutError:
                raise can.CanTimeoutError() from None
            except OSError as exc:
                raise can.CanOperationError(f"failed to send via socket: {exc}") from exc

        def shutdown(self) -> None:
            super().shutdown()
            self._tx.close()

    return Multicast


def multicast_bus(**kwargs) -> can.BusABC:
    """python-can's UdpMulticastBus (same keyword arguments) that does not hear its own frames.
    can.CanInitializationError naming the cause when the group cannot be reached from here."""
    from can.interfaces.udp_multicast import UdpMulticastBus
    from can.interfaces.udp_multicast.utils import is_msgpack_installed
    if not is_msgpack_installed(raise_exception=False):
        raise can.CanInterfaceNotImplementedError(
            "python-can's udp_multicast interface needs msgpack (pip install 'caic[multicast]')")
    group = kwargs.get("channel", UdpMulticastBus.DEFAULT_GROUP_IPv6)
    hops = int(kwargs.get("hop_limit", 1))
    why = probe(group, hops)
    loopback = False
    if why is not None and not why.startswith("not "):   # no route for the group: on lo alone, if that works
        on_lo = probe(group, hops, loopback=True)
        if on_lo is not None:
            why = f"{why}; on lo: {on_lo}"
        else:
            why, loopback = None, True
    if why is not None:
        raise can.CanInitializationError(f"multicast group {group} is not reachable on this machine: {why}")
    kwargs.pop("interface", None)
    return _multicast_class()(loopback=loopback, **kwargs)
