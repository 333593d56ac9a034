"""`caic hub`: a loopback CAN hub speaking the socketcand protocol, for buses across processes.

python-can's stock `socketcand` interface connects to it (interface="socketcand", host, port,
channel). Every frame a client sends on a channel reaches every other client that opened the same
channel, in order, as a CAN bus would (no echo to the sender). Only the part of the protocol that
python-can uses is served: `< open CH >`, `< rawmode >`, `< send ID DLC B.. >`, `< echo >`; frames
go out as `< frame ID SEC.USEC HEX >`. Binds to loopback only unless told otherwise.
"""
from __future__ import annotations

import gc
import socket
import socketserver
import threading
import time

DEFAULT_PORT = 29536


class _Client(socketserver.BaseRequestHandler):
    def setup(self):
        self.request.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.channel = None
        self.lock = threading.Lock()
        self.request.sendall(b"< hi >")

    def send(self, text: str) -> None:
        with self.lock:
            self.request.sendall(text.encode())

    def handle(self):
        hub = self.server
        buf = ""
        while True:
            try:
                chunk = self.request.recv(65536)
            except OSError:
                break
            if not chunk:
                break
            buf += chunk.decode(errors="replace")
            while True:
                start = buf.find("<")
                end = buf.find(">", start + 1)
                if start < 0 or end < 0:
                    buf = buf[start:] if start >= 0 else ""
                    break
                self.command(buf[start + 1:end].strip().split())
                buf = buf[end + 1:]
        hub.leave(self)

    def command(self, words):
        hub = self.server
        if not words:
            return
        if words[0] == "open" and len(words) == 2:
            self.channel = words[1]
            hub.join(self)
            self.send("< ok >")
        elif words[0] == "rawmode":
            self.send("< ok >")
        elif words[0] == "echo":
            self.send("< echo >")
        elif words[0] == "send" and len(words) >= 3 and self.channel is not None:
            try:
                can_id = words[1]
                dlc = int(words[2], 16)
                data = bytes(int(b, 16) for b in words[3:3 + dlc])
            except ValueError:
                self.send("< error bad send >")
                return
            t = time.time()
            hub.broadcast(self, f"< frame {can_id} {int(t)}.{int((t % 1) * 1e6):06d} {data.hex().upper()} >")
        else:
            self.send("< error unknown command >")


class Hub(socketserver.ThreadingTCPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT):
        super().__init__((host, port), _Client)
        self.clients = set()
        self.members = threading.Lock()
        self.frames = 0

    def join(self, client):
        with self.members:
            self.clients.add(client)

    def leave(self, client):
        with self.members:
            self.clients.discard(client)

    def broadcast(self, sender, text: str) -> None:
        with self.members:
            targets = [c for c in self.clients if c is not sender and c.channel == sender.channel]
            self.frames += 1
        for c in targets:
            try:
                c.send(text)
            except OSError:
                self.leave(c)


def serve(host: str, port: int, ready=None) -> None:
    with Hub(host, port) as hub:
        gc.collect()
        gc.freeze()  # keep full collections short while frames flow
        if ready is not None:
            ready(hub)
        hub.serve_forever(poll_interval=0.1)
